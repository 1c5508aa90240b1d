"""The quick validation suite (what `dlsm validate --quick` runs): DLSM against VWS and the exact pulse.

Quick mode uses coarser lattices (lr = 1/100 for joints, 1/50 for the coarse check) than the paper's
1/420, so each bound below is the issue's bound for that lr; the full-resolution figures are in
docs/validation.md (made by `make validate`).
"""

import json

import pytest

from dlsm_plugin.cli import main
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.validation.report import criteria
from dlsm_plugin.validation.suite import SuiteConfig, run_suite


@pytest.fixture(scope="module")
def quick_results():
    return run_suite(SuiteConfig.quick_config())


@pytest.mark.slow
def test_quick_suite_meets_every_acceptance_figure(quick_results):
    failed = [(c, m) for c, ok, m in criteria(quick_results) if not ok]
    assert not failed, failed


@pytest.mark.slow
def test_single_joint_matches_vws(quick_results):
    # lr = 1/100: the 20 kHz half-sine spans 50 particles per half wavelength; dispersion shifts |T1|
    # by < 0.1 %, inside the 0.5 % bar
    for r in quick_results["studies"]["single_joint"]["fine"]:
        assert abs(r["T_error"]) < 5e-3, r
    # the DLSM peak ratio lies between the harmonic |T1| at 20 kHz and 1: the pulse's low
    # frequencies pass more easily (a check on the physics, independent of VWS)
    for r in quick_results["studies"]["single_joint"]["fine"]:
        assert r["T1_harmonic"] < r["T_dlsm"] < 1.0


@pytest.mark.slow
def test_intact_error_falls_with_lr(quick_results):
    rows = sorted(quick_results["studies"]["intact_lr"]["rows"], key=lambda r: -r["lr"])
    errs = [r["l2_error_mean"] for r in rows]
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    # convergence order from the two finest lr (1/40, 1/100; at 1/10 the pulse is destroyed, 62 %):
    # the phase error is second order in lr, but the half-sine's kinks (spectrum ~ 1/f^2) put its
    # L2 error at about lr^1.5 (measured 1.5-1.6 over 1/40 ... 1/420, docs/validation.md); a first-
    # order defect (a boundary, the source) would give <= 1
    import math

    order = math.log(errs[-2] / errs[-1]) / math.log(rows[-2]["lr"] / rows[-1]["lr"])
    assert order > 1.3, (order, errs)


def test_validate_cli_writes_report(tmp_path):
    out = tmp_path / "val"
    assert main(["validate", "--quick", "--only", "single_joint", "--out", str(out)]) == 0
    data = json.loads((out / "results.json").read_text())
    assert data["criteria"] and all(c["passed"] for c in data["criteria"])
    assert (out / "report.md").read_text().count("|") > 20
    assert (out / "fig7_T1_vs_Kn.png").stat().st_size > 10_000


@pytest.fixture(scope="module")
def joint_law_results():
    return run_suite(SuiteConfig.quick_config(), only=("barton_bandis", "coulomb"))


@pytest.mark.slow
def test_joint_laws_with_state_meet_their_figures(joint_law_results):
    # lr = 1/100 (the issue's): Barton-Bandis |T1| within 0.5 % at three amplitudes over which it
    # changes by >= 20 %, 4 joints within 1 %; Coulomb: the S peak and the slip within 1 %, one
    # case slipping and one sticking (criteria in validation/report.py)
    crit = criteria(joint_law_results)
    assert len(crit) == 3 and all(ok for _, ok, _ in crit), crit
    bb = joint_law_results["studies"]["barton_bandis"]
    # the physics apart from the reference: |T1| grows with the amplitude from the linear joint's
    # (the joint stiffens as it closes), and the closure stays below max_closure
    Ts = [r["T_dlsm"] for r in bb["rows"]]
    assert bb["T_linear"] < Ts[0] < Ts[1] < Ts[2] < 1.0
    assert all(r["closure_max_dlsm"] < r["max_closure"] for r in bb["rows"])
    for r in bb["rows"]:  # the first joint's closure history against the reference's (peak)
        assert abs(r["closure_max_error"]) < 5e-3, r
    cs = joint_law_results["studies"]["coulomb"]["rows"]
    slips, sticks = (next(r for r in cs if r["slips"] == flag) for flag in (True, False))
    assert sticks["slip_dlsm"] == 0.0  # below its strength it never slips
    # the slipping joint caps the transmitted shear stress at its strength: T Zs v = S (to 1 %)
    assert slips["T_dlsm"] * PAPER_ROCK.Zs * slips["amplitude"] == pytest.approx(slips["strength"], rel=1e-2)
    assert all(r["normal_stress_drift"] < 1e-9 for r in cs)  # the S wave leaves sigma_n alone


def test_validate_cli_coulomb_section(tmp_path):
    # the Coulomb study through dlsm validate: its criterion, its table with runtimes, its plot
    out = tmp_path / "val"
    assert main(["validate", "--quick", "--only", "coulomb", "--out", str(out), "--strict"]) == 0
    data = json.loads((out / "results.json").read_text())
    assert [c["passed"] for c in data["criteria"]] == [True] and "Coulomb" in data["criteria"][0]["criterion"]
    report = (out / "report.md").read_text()
    assert "## Coulomb joint" in report and "run (s)" in report
    assert (out / "coulomb_slip.png").stat().st_size > 10_000


@pytest.mark.slow
def test_oblique_incidence_meets_the_bar(quick_results, tmp_path):
    # lr = 1/100, kn = ks = 400 GPa/m, 0 and 30 deg (60 deg, a 5.7e5-particle slab, only in the full
    # suite). The bar, 1 % on the transmitted P and the converted SV peaks: P is within
    # 0.04 %; the SV at 30 deg is 0.89-0.97 % low, the lattice's joint letting through a little
    # less shear (its cut-bond layer is slightly too compliant in shear; the error falls as
    # lr^1.5-1.8: 4.8 % at 1/40, 0.3 % at 1/200), so this bar is close. At 0 deg nothing converts.
    ob = quick_results["studies"]["oblique"]
    assert {r["theta_deg"] for r in ob["rows"]} == {0.0, 30.0}
    for r in ob["rows"]:
        assert abs(r["P_error"]) < 1e-2 and abs(r["S_error"]) < 1e-2, r
        if r["theta_deg"] == 0.0:
            assert abs(r["S_dlsm"]) < 1e-12
        else:  # the converted SV with the reference's sign (polarisation (-p, q_S) Cs, analytic.oblique)
            assert r["S_ref"] > 0.1 and r["S_dlsm"] > 0.0
        assert r["side_slack_s"] > 0.0  # every window read before a side effect could arrive
    from dlsm_plugin.validation.report import write_report

    report = write_report({**quick_results, "studies": {"oblique": ob}}, tmp_path).read_text()
    assert "## Oblique incidence" in report and report.count("| 30 deg |") == 2
    for png in ("oblique_T_vs_angle.png", "oblique_waveforms.png"):
        assert (tmp_path / png).stat().st_size > 10_000


@pytest.mark.slow
def test_rotated_lattice_joint_is_as_exact_as_the_aligned_one(quick_results, tmp_path):
    # The Table 1 joint (kn = 400 GPa/m) at lr = 1/100 with the per-particle shares. The joint's own
    # error (against the same column without the joint, passed through the exact joint: the
    # lattice's dispersion over the travel cancels): periodic columns measured -0.017 % aligned and
    # -0.019 / -0.032 / -0.053 % at 15 / 30 / 45 deg, the bar 0.1 % (what is left is the
    # static extra compliance of 0.02-0.06 d/M, tests/joints/test_laws.py, with kn d / M = 0.024
    # at this lr); roller sides 20 d apart measured -0.058 / -0.439 / -0.044 %, 40 d apart -0.080 /
    # -0.066 / -0.041 %, bar 0.5 % (the joint's stiffness follows the lattice's impedance beside the
    # ragged faces, JS-5 of joints/shares.py: without it 20 d read -0.65 % at 30 deg). Against VWS
    # the aligned column reads +0.10 %: the dispersion of the 100 d pulse over the column, which the
    # joint error leaves out.
    rs = quick_results["studies"]["rotated_shares"]
    periodic = [r for r in rs["rows"] if r["column"] == "periodic"]
    roller = [r for r in rs["rows"] if r["column"] == "roller"]
    assert {r["rotation_deg"] for r in periodic} == {0.0, 15.0, 30.0, 45.0} and roller
    for r in periodic:
        assert abs(r["joint_error"]) < 1e-3, r
        assert r["rotation_deg"] == 0.0 or r["shares_solved"] > 0 and r["shares_kept"] == 0, r
    assert {r["width_d"] for r in roller} == {20.0, 40.0}
    for r in roller:
        assert abs(r["joint_error"]) < 5e-3, r
        assert r["rotation_deg"] == 0.0 or r["shares_solved"] > 0 and r["shares_kept"] == 0, r
    aligned = next(r for r in periodic if r["rotation_deg"] == 0.0)
    assert abs(aligned["joint_error"]) < abs(aligned["T_error"])  # the dispersion is what it leaves out
    from dlsm_plugin.validation.report import write_report

    report = write_report({**quick_results, "studies": {"rotated_shares": rs}}, tmp_path).read_text()
    assert "## Rotated lattices" in report and report.count("| balanced |") == len(rs["rows"])
    assert (tmp_path / "rotated_shares.png").stat().st_size > 10_000
