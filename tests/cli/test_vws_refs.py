"""``dlsm vws`` with the references beyond the linear P joint (--law, --wave, --incidence-deg):
each mode gives what its library function gives, writes its columns, and refuses a bad or unused
option with one line naming it."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from dlsm_plugin.analytic import oblique, vws
from dlsm_plugin.analytic.coulomb_s import Coulomb, s_transient
from dlsm_plugin.analytic.nonlinear_p import BartonBandis, p_transient
from dlsm_plugin.cli import main
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.sources.pulses import HalfSine

F = 20e3
DT = 1.0 / (1000 * F)
COMMON = ["--frequency", "20e3", "--dt", str(DT)]


def run_json(capsys, argv):
    rc = main(["vws", *argv, *COMMON, "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    return json.loads(out.out)


def read_csv(path):
    with open(path) as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
    return rows[0], np.array(rows[1:], dtype=float)


def test_default_is_the_linear_vws_and_says_so(capsys):
    d = run_json(capsys, ["--kn", "400e9"])
    assert d["mode"] == "vws" and d["wave"] == "p" and d["law"] == "linear"
    ref = vws.transmitted_transient(HalfSine(F), DT, 400e9, [0.0])
    assert d["T"] == pytest.approx(ref.T, rel=1e-12)


def test_barton_bandis_set(capsys, tmp_path):
    """Four joints, 5 m/s: the JSON is p_transient's; the CSV has each joint's stress and
    closure; the closure stays below max_closure; the stiffening joints pass more than linear
    ones of the initial kn (T 0.999 against 0.71)."""
    out = tmp_path / "bb.csv"
    argv = ["--law", "barton-bandis", "--kn", "1e12", "--max-closure", "1e-5", "--amplitude", "5"]
    d = run_json(capsys, argv + ["--joints", "4", "--xi", "0.2", "--out", str(out)])
    x = vws.joint_set_positions(4, 0.2 * PAPER_ROCK.Cp / F)
    ref = p_transient(HalfSine(F, 5.0), DT, BartonBandis(1e12, 1e-5), x)
    assert d["mode"] == "nonlinear-p" and d["T"] == pytest.approx(ref.T, rel=1e-12)
    assert 0.0 < d["max_closure_ratio"] < 1.0 and d["T"] > d["T_linear"] + 0.2
    assert abs(d["energy_balance"]) < 1e-6
    names, data = read_csv(out)
    assert names[:4] == ["time", "incident", "transmitted", "reflected"]
    assert names[4:] == [f"{q}_{j}" for j in range(1, 5) for q in ("stress", "closure")]
    assert np.max(data[:, 5::2]) < 1e-5  # closures


def test_barton_bandis_with_infinite_max_closure_is_the_linear_vws(capsys):
    """max_closure 1e6 m and a huge tensile strength: T and R as the linear VWS's (to 1e-5: the
    FFT's sampling error at 1000 samples per period, 3e-6)."""
    d = run_json(
        capsys, ["--law", "barton-bandis", "--kn", "400e9", "--max-closure", "1e6", "--tensile-strength", "1e30"]
    )
    assert d["T"] == pytest.approx(d["T_linear"], abs=1e-5) and d["R"] == pytest.approx(d["R_linear"], abs=1e-5)


def test_coulomb_s_joint(capsys, tmp_path):
    """An S wave on a Coulomb joint: the JSON is s_transient's (strength 1.65 MPa: it slips and
    dissipates); the HDF5 file has tau, jump and slip of the joint."""
    h5py = pytest.importorskip("h5py")
    out = tmp_path / "c.h5"
    argv = ["--wave", "sv", "--law", "coulomb", "--ks", "400e9", "--normal-stress", "2e6"]
    d = run_json(capsys, argv + ["--friction-angle-deg", "30", "--cohesion", "0.5e6", "--out", str(out)])
    ref = s_transient(HalfSine(F), DT, Coulomb(400e9, 2e6, 30.0, 0.5e6), [0.0])
    assert d["mode"] == "coulomb-s" and d["T"] == pytest.approx(ref.T, rel=1e-12)
    assert d["strength"] == pytest.approx(0.5e6 + 2e6 * np.tan(np.radians(30.0)), rel=1e-14)
    assert d["peak_shear_stress"] == pytest.approx(d["strength"], rel=1e-12)
    assert d["energy"]["dissipated"] > 0.3 * d["energy"]["incident"] and abs(d["energy_balance"]) < 1e-6
    with h5py.File(out) as h5:
        assert {"tau_1", "jump_1", "slip_1", "transmitted"} <= set(h5)
        assert h5.attrs["mode"] == "coulomb-s"


def test_linear_sh_set_at_an_angle(capsys):
    d = run_json(capsys, ["--wave", "sh", "--incidence-deg", "30", "--ks", "400e9", "--joints", "3", "--xi", "0.3"])
    x = vws.joint_set_positions(3, 0.3 * PAPER_ROCK.Cs / F)
    ref = vws.shear_transient(HalfSine(F), DT, 400e9, x, incidence_deg=30.0)
    assert d["mode"] == "linear-s" and d["T"] == pytest.approx(ref.T, rel=1e-12)
    assert d["wavelength"] == pytest.approx(PAPER_ROCK.Cs / F)


def test_oblique_p(capsys, tmp_path):
    """P at 40 deg: the four peak ratios of oblique_transient, the coefficients at 20 kHz with
    their flux summing to 1, and four waveform columns."""
    out = tmp_path / "o.csv"
    d = run_json(capsys, ["--incidence-deg", "40", "--kn", "1000e9", "--ks", "400e9", "--out", str(out)])
    ref = oblique.oblique_transient(HalfSine(F), DT, 1000e9, 400e9, wave="p", incidence_deg=40.0)
    assert d["mode"] == "oblique"
    assert d["peaks"] == pytest.approx(ref.peaks, rel=1e-12)
    assert d["coefficients_at_frequency"]["flux"] == pytest.approx(1.0, abs=1e-12)
    assert d["angles"]["s"] == pytest.approx(20.14, abs=0.01)
    names, data = read_csv(out)
    assert names == ["time", "incident", *oblique.OUTPUTS]
    assert np.max(np.abs(data[:, 4])) == pytest.approx(ref.peaks["transmitted_p"], rel=1e-9)


def test_human_summary(capsys):
    rc = main(["vws", "--wave", "sv", "--law", "coulomb", "--ks", "400e9", "--normal-stress", "2e6",
               "--friction-angle-deg", "30", *COMMON])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0 and out.startswith("coulomb-s:") and "energy balance" in out and "linear joint: T =" in out


@pytest.mark.parametrize(
    "argv, option",
    [
        (["--wave", "x", "--kn", "1e12"], "--wave = 'x': allowed p, sv, sh"),
        (["--law", "mohr", "--kn", "1e12"], "--law = 'mohr': allowed linear, barton-bandis, coulomb"),
        (["--law", "coulomb", "--kn", "1e12"], "--law = 'coulomb': for --wave p"),
        (["--wave", "sv", "--law", "barton-bandis", "--ks", "1e12"], "--law = 'barton-bandis'"),
        (["--frequency", "20e3"], "--kn = None: needed for --wave p"),
        (["--law", "barton-bandis", "--kn", "1e12"], "--max-closure = None: needed"),
        (["--law", "barton-bandis", "--kn", "1e12", "--max-closure", "-1"], "--max-closure = -1.0: allowed 0 < value"),
        (["--law", "barton-bandis", "--kn", "1e12", "--max-closure", "1e-5", "--tensile-strength", "-2"], "--tensile-strength"),
        (["--law", "barton-bandis", "--kn", "1e12", "--max-closure", "1e-5", "--observe-offset", "0.1"], "--observe-offset = 0.1: not used"),
        (["--kn", "1e12", "--max-closure", "1e-5"], "--max-closure = 1e-05: not used by --wave p --law linear"),
        (["--kn", "1e12", "--ks", "1e12"], "--ks = 1000000000000.0: not used"),
        (["--wave", "sv", "--law", "coulomb", "--ks", "1e12", "--kn", "1e12", "--normal-stress", "1e6", "--friction-angle-deg", "30"], "--kn = 1000000000000.0: not used"),
        (["--wave", "sv", "--law", "coulomb", "--ks", "1e12", "--friction-angle-deg", "30"], "--normal-stress = None: needed"),
        (["--wave", "sv", "--law", "coulomb", "--ks", "1e12", "--normal-stress", "1e6", "--friction-angle-deg", "95"], "--friction-angle-deg = 95.0: allowed 0 <= value < 90"),
        (["--wave", "sv", "--law", "coulomb", "--ks", "1e12", "--normal-stress", "1e6", "--friction-angle-deg", "30", "--dilation-angle-deg", "5"], "--dilation-angle-deg = 5.0: only 0"),
        (["--incidence-deg", "95", "--kn", "1e12"], "--incidence-deg = 95.0: allowed 0 <= value < 90"),
        (["--incidence-deg", "30", "--kn", "1e12", "--ks", "1e12", "--joints", "2", "--xi", "0.2"], "--joints = 2: oblique incidence"),
        (["--incidence-deg", "30", "--kn", "1e12"], "--ks = None: needed"),
        (["--wave", "sv", "--incidence-deg", "40", "--kn", "1e12", "--ks", "1e12"], "--incidence-deg = 40.0: --wave sv: allowed 0 <= value < 32.4"),
        (["--incidence-deg", "30", "--law", "barton-bandis", "--kn", "1e12"], "--law = 'barton-bandis': oblique"),
    ],
)  # fmt: skip
def test_errors_name_the_option_and_exit_2(capsys, argv, option):
    rc = main(["vws", *argv, *([] if "--frequency" in argv else ["--frequency", "20e3"])])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and option in err, err
