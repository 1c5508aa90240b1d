"""Runs on the stencil force path ([solver] path; solver/grid_stepping.py) against the csr path."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation, write_run

ROCK = {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987}
D = 2e-3


def _box(path: str, **time) -> dict:
    """The large-models box in small (9 x 16 x 7 particles): viscous faces, a source on ymax,
    hybrid formulation (volumetric particles and one-sided shares beside the edges)."""
    faces = ("xmin", "xmax", "ymin", "zmin", "zmax")
    return {
        "material": ROCK,
        "lattice": {"diameter": D},
        "domain": {"box": [[0, 0, 0], [8 * D, 15 * D, 6 * D]], "reduce": False},
        "boundaries": {f: "viscous" for f in faces},
        "source": {"face": "ymax", "pulse": "half-sine", "frequency": 2e5},
        "probes": [
            {"name": "mid", "point": [4 * D, 7 * D, 3 * D]},
            {"name": "edge", "point": [0.0, 14 * D, 0.0]},
            {"name": "plane", "point": [4 * D, 4 * D, 3 * D], "average": "plane"},
        ],
        "time": {"duration": 1.2e-5, "dt": 2e-7, **time},
        "solver": {"path": path},
    }


def _run(path: str, stepping: str = "auto", **time):
    sim = Simulation(parse_scene(_box(path, **time)), stepping=stepping)
    return sim, sim.run(progress=False)


@pytest.fixture(scope="module")
def csr_run():
    return _run("csr")


def test_stencil_run_gives_the_csr_probes(csr_run):
    sim_c, a = csr_run
    sim_s, b = _run("stencil")
    assert a.summary["path"] == "csr" and b.summary["path"] == "stencil"
    assert b.summary["stepping"] == "grid" and b.summary["completed"]
    assert np.array_equal(a.time, b.time) and len(a.time) == 60
    for name, fields in a.probes.items():
        for q, x in fields.items():
            # the paths sum the same bond terms in another order: round-off (~1e-16 per term),
            # raised in the stress by the strain's difference quotient (u_j - u_i) to ~1e-13
            assert np.abs(b.probes[name][q] - x).max() <= 1e-12 * np.abs(x).max(), (name, q)
    assert np.abs(a.probes["mid"]["velocity"]).max() > 0  # the wave got there
    for x in ("u", "v", "f"):
        ref = getattr(sim_c.integrator, x)
        assert np.abs(getattr(sim_s.integrator, x) - ref).max() <= 1e-12 * np.abs(ref).max(), x


def test_grid_stepping_is_the_per_step_stencil_loop_bit_for_bit():
    ref, a = _run("stencil", stepping="python")
    sim, b = _run("stencil", record_every=3)  # records inside and at the ends of spans
    _, c = _run("stencil", stepping="python", record_every=3)
    assert a.summary["stepping"] == "python" and b.summary["stepping"] == "grid"
    for name, fields in c.probes.items():
        for q, x in fields.items():
            assert np.array_equal(b.probes[name][q], x), (name, q)
    for x in ("u", "v", "f"):
        assert np.array_equal(getattr(ref.integrator, x), getattr(sim.integrator, x)), x
    assert np.array_equal(ref.region.eps, sim.region.eps)  # strain of the last force evaluation


def _h5_arrays(path):
    out = {}
    with h5py.File(path, "r") as h5:
        h5.visititems(lambda name, obj: out.__setitem__(name, obj[...]) if isinstance(obj, h5py.Dataset) else None)
    return out


def test_stencil_checkpoint_resume_and_fields(tmp_path, csr_run):
    def scene(path="stencil"):
        s = _box(path)
        s["output"] = {"fields_every": 20, "fields": ["displacement", "stress"], "checkpoint_every": 25}
        return parse_scene(s)

    full_dir, cut_dir, csr_dir = tmp_path / "full", tmp_path / "cut", tmp_path / "csr"
    full = Simulation(scene()).run(progress=False, out=full_dir)
    write_run(full, full_dir, scene())
    cut = Simulation(scene())
    part = cut.run(progress=False, out=cut_dir, stop_after_steps=37)
    assert part.interrupted and json.loads((cut_dir / "summary.json").read_text())["path"] == "stencil"
    sim = Simulation(scene())
    sim.restore(cut_dir / "checkpoint.npz")
    assert sim.integrator.step_index == 37
    rest = sim.run(progress=False, out=cut_dir)
    write_run(rest, cut_dir, scene())
    assert rest.summary["completed"] and rest.summary["resumed_from_step"] == 37
    a, b = _h5_arrays(full_dir / "probes.h5"), _h5_arrays(cut_dir / "probes.h5")
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)  # bit-identical
    # the stress field (the stencil's strain at u[n]) against the csr path's
    ref = Simulation(scene("csr")).run(progress=False, out=csr_dir)
    assert ref.summary["path"] == "csr"
    snaps = sorted(p.name for p in (full_dir / "fields").glob("step_*.h5"))
    assert snaps == sorted(p.name for p in (csr_dir / "fields").glob("step_*.h5")) and len(snaps) == 3
    fs, fc = _h5_arrays(full_dir / "fields" / snaps[-1]), _h5_arrays(csr_dir / "fields" / snaps[-1])
    for k, x in fc.items():
        if x.dtype.kind == "f" and np.abs(x).max() > 0:
            assert np.abs(fs[k] - x).max() <= 1e-12 * np.abs(x).max(), k  # round-off, as the probes


def test_stencil_run_releases_the_bond_rows_and_remakes_them_to_the_bit(csr_run):
    # after set-up a stencil model keeps no per-entry bond rows (the grid plan has its own class
    # constants) and grid stepping no particle-order update coefficients; both come back, the
    # same bits, when read (here: the csr model built from the same scene holds the originals)
    sim_c, a = csr_run
    sim_s, b = _run("stencil")
    r, rc = sim_s.region, sim_c.region
    assert r._rows_released and set(r._rows) == {"indptr"} and sim_s.integrator._ab is None
    assert not rc._rows_released  # the csr plan reads them
    assert b.summary["kn"] == a.summary["kn"] and b.summary["n_bonds"] == a.summary["n_bonds"]
    for name in ("nbr", "kn", "ks", "indptr"):
        x, y = getattr(r, name), getattr(rc, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    ab, ab_c = sim_s.integrator.coefficients(), sim_c.integrator.coefficients()
    assert all(np.array_equal(x, y) for x, y in zip(ab, ab_c))
