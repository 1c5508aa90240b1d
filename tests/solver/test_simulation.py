"""The run driver's progress bar (dlsm_plugin.solver.simulation)."""

from __future__ import annotations


from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation, _progress

from tests.support import column_scene


def test_progress_bar(capsys):
    _progress(500, 1000, 2.0, done=500)
    err = capsys.readouterr().err
    assert "500/1000 steps" in err and "250 steps/s" in err and "ETA   2.0 s" in err
    # quiet when stderr is not a terminal (as under pytest) or when asked
    s = column_scene(length=0.01, d=1e-3)
    Simulation(parse_scene(s)).run()
    Simulation(parse_scene(s)).run(progress=False)
    assert capsys.readouterr().err == ""
