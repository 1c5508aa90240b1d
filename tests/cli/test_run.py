"""`dlsm run` refuses to overwrite an output folder, and to resume without a checkpoint."""

from __future__ import annotations


from dlsm_plugin.cli import main
from tests.support import TESTS

HERE = TESTS


def test_existing_output_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    rc = main(["run", str(HERE.parent / "examples" / "intact_column.toml"), "--out", str(out), "--quiet"])
    assert rc == 2
    assert "pass --force" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "precious"


def test_resume_without_checkpoint_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    rc = main(["run", str(HERE.parent / "examples" / "intact_column.toml"), "--out", str(out), "--resume"])
    assert rc == 2
    assert "no checkpoint.npz to resume from" in capsys.readouterr().err
