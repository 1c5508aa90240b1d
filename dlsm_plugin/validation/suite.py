"""The validation suite behind ``dlsm validate``: the paper's section 4, DLSM against exact/VWS.

Studies (each returns rows of numbers; the report puts DLSM, the reference and the error side by side):
    intact_lr      Fig 5: intact column, transmitted half-sine vs the exact delayed pulse, error vs lr
    single_joint   Fig 7: |T1| vs Kn = kn/(omega Z), DLSM vs VWS (peak ratio) at lr = 1/420 and 1/100
    rotation       Table 1: |T1| at kn = 400 GPa/m for lattice rotations 0/15/30/45 deg
    joint_set      Fig 9: |TN| vs xi for N = 1, 2, 4, 8 at kn = 1000 GPa/m
    waveforms      Figs 8 and 10: transmitted waveforms at kn = 2000 GPa/m, 1 joint and 8 joints (xi = 0.2)

and the joint laws with state beyond the seed (docs/validation.md), against the exact time-domain
references of :mod:`dlsm_plugin.analytic`:
    barton_bandis  |T1| of a Barton-Bandis joint against the incident amplitude, and 4 joints
                   (:mod:`~dlsm_plugin.analytic.nonlinear_p`)
    coulomb        a normally incident S wave on a Coulomb joint under an initial normal stress:
                   transmitted peak and slip, a joint that slips and one that does not
                   (:mod:`~dlsm_plugin.analytic.coulomb_s`)

and oblique incidence, beyond the paper:
    oblique        a P wave at 0/30/60 deg on one joint (kn = ks = 400 GPa/m), the transmitted P and
                   converted SV against Schoenberg's reference (:mod:`~dlsm_plugin.validation.oblique_cases`)
    rotated_shares |T1| on rotated lattices with per-particle joint shares, periodic and roller
                   columns, against VWS and against the intact column through the exact joint
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.analytic import vws
from dlsm_plugin.errors import RunFailed
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.sources.pulses import HalfSine
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation
from dlsm_plugin.validation import cases, oblique_cases

log = logging.getLogger(__name__)
Cp = PAPER_ROCK.Cp


@dataclass(frozen=True)
class SuiteConfig:
    quick: bool = False
    intact_lr: tuple = (1 / 10, 1 / 20, 1 / 40, 1 / 60, 1 / 100, 1 / 200, 1 / 420)
    Kn: tuple = (0.05, 0.1, 0.2, 0.3575, 0.5, 1.0, 2.0, 5.0, 10.0)
    lr_joint: float = cases.LR_PAPER
    lr_coarse: float = 1 / 100
    rotations: tuple = (0.0, 15.0, 30.0, 45.0)
    rotation_lr: float = cases.LR_PAPER
    joint_counts: tuple = (1, 2, 4, 8)
    xis: tuple = (0.05, 0.1, 0.2, 0.3, 0.5, 1.0)
    joint_set_lr: float = cases.LR_PAPER
    # joint laws with state (lr = d / wavelength of the wave: P for Barton-Bandis, S for Coulomb)
    bb_Kn: float = 0.2  # initial stiffness kn / (omega Z)
    bb_max_closure: float = 1e-5  # m
    bb_amplitudes: tuple = (0.01, 0.1, 0.3)  # m/s: |T1| 0.495 ... 0.715
    bb_set: tuple = (4, 0.1, 0.3)  # N joints, xi, amplitude
    bb_lr: float = 1 / 100
    coulomb_Ks: float = 0.5  # ks / (omega Zs)
    coulomb_friction_deg: float = 30.0
    coulomb_normal_stress: tuple = (3e6, 10e6)  # Pa: slips (S = 1.73 MPa), sticks (S = 5.77 MPa)
    coulomb_amplitude: float = 1.0  # m/s: incident shear stress Zs v = 4.77 MPa
    coulomb_lr: float = 1 / 100
    # oblique incidence on one joint
    oblique_angles: tuple = (0.0, 30.0, 60.0)
    oblique_lr: float = 1 / 100
    oblique_fine: tuple = ((30.0, 1 / 200),)  # (angle, lr): the convergence check beside the bar
    oblique_kn: float = 400e9
    oblique_ks: float = 400e9
    # rotated lattices with per-particle joint shares (the Table 1 joint at a coarse lr)
    rotated_angles: tuple = (0.0, 15.0, 30.0, 45.0)
    rotated_lr: float = 1 / 100
    rotated_columns: tuple = (0.0, 20.0, 40.0)  # 0: periodic; else roller sides that many d apart
    rotated_shares: tuple = ("balanced", "area")

    @classmethod
    def quick_config(cls) -> "SuiteConfig":
        return cls(
            quick=True,
            intact_lr=(1 / 10, 1 / 20, 1 / 40, 1 / 100),
            Kn=(0.1, 0.5, 2.0),
            lr_joint=1 / 100,
            lr_coarse=1 / 50,
            rotations=(0.0, 15.0, 30.0, 45.0),
            rotation_lr=1 / 200,
            joint_counts=(2, 4),
            xis=(0.1, 0.5),
            joint_set_lr=1 / 100,
            oblique_angles=(0.0, 30.0),  # 60 deg is a 5.7e5-particle slab: the full suite only
            oblique_fine=(),
            rotated_columns=(0.0, 20.0, 40.0),
            rotated_shares=("balanced",),
        )  # the joint laws with state run as in the full suite (lr = 1/100 already, < 1 s a run)


def _run(scene_dict: dict):
    sim = Simulation(parse_scene(scene_dict))
    t0 = time.perf_counter()
    r = sim.run(progress=False)
    if r.failure is not None:  # a study of a run that went wrong is no pass
        raise RunFailed(r.failure)
    r.summary["total_wall_s"] = time.perf_counter() - t0 + sim.build_time + sim.dt_time
    return r


def _rel_l2(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# --------------------------------------------------------------------------- Fig 5
def study_intact_lr(cfg: SuiteConfig) -> dict:
    rows = []
    for lr in cfg.intact_lr:
        scene, info = cases.intact_scene(lr)
        r = _run(scene)
        pulse = HalfSine(info["frequency"])
        L = info["length"]
        l2s, peaks = [], []
        for name, y in info["probes"].items():
            v = -r.probes[name]["velocity"][:, 1]
            exact = pulse(r.time - (L - y) / Cp)
            l2s.append(_rel_l2(v, exact))
            peaks.append(abs(v.max() - 1.0))
        rows.append(
            {
                "lr": lr,
                "d_over_lambda": f"1/{round(1 / lr)}",
                "frequency_Hz": info["frequency"],
                "l2_error_mean": float(np.mean(l2s)),
                "l2_error_max": float(np.max(l2s)),
                "peak_error_mean": float(np.mean(peaks)),
                "peak_error_max": float(np.max(peaks)),
                "n_particles": r.summary["n_particles"],
                "n_steps": r.summary["n_steps"],
                "wall_s": r.summary["wall_time_s"],
            }
        )
        log.info("intact lr=1/%d: L2 %.3g%%", round(1 / lr), 100 * np.mean(l2s))
    return {"rows": rows}


# --------------------------------------------------------------------------- joints
def _jointed_run(kn, n_joints=1, spacing=0.0, lr=cases.LR_PAPER, rotation_deg=0.0, tail_pulses=1.5):
    scene, info = cases.jointed_scene(kn, n_joints, spacing, lr, rotation_deg, tail_pulses)
    r = _run(scene)
    lay = info["layout"]
    T, inc_peak, ref, v_tr, ref_on_grid = cases.jointed_transmission(r.time, r.probes, lay, kn, lay.length)
    return {
        "T_dlsm": T,
        "T_vws": ref.T,
        "T_error": T / ref.T - 1.0,
        "incident_peak": inc_peak,
        "waveform_l2": _rel_l2(v_tr, ref_on_grid),
        "time": r.time,
        "v_transmitted": v_tr,
        "v_vws": ref_on_grid,
        "n_particles": r.summary["n_particles"],
        "n_steps": r.summary["n_steps"],
        "wall_s": r.summary["wall_time_s"],
        "total_wall_s": r.summary["total_wall_s"],
        "d": info["d"],
        "rotation_exact_deg": scene["lattice"]["rotation_deg"],
        "width": scene["domain"]["box"][1][0],
    }


def _strip(res: dict) -> dict:
    return {k: v for k, v in res.items() if not isinstance(v, np.ndarray)}


def study_single_joint(cfg: SuiteConfig) -> dict:
    omega, Z = 2 * np.pi * cases.F_PAPER, PAPER_ROCK.Z
    out = {}
    for label, lr in (("fine", cfg.lr_joint), ("coarse", cfg.lr_coarse)):
        rows = []
        for Kn in cfg.Kn:
            kn = Kn * omega * Z
            res = _jointed_run(kn, lr=lr)
            rows.append(
                {"Kn": Kn, "kn_Pa_per_m": kn, "T1_harmonic": float(vws.t1_harmonic(Kn)), "lr": lr, **_strip(res)}
            )
            log.info("single joint Kn=%.3g lr=1/%d: T %.5f vs VWS %.5f", Kn, round(1 / lr), res["T_dlsm"], res["T_vws"])
        out[label] = rows
    return out


def study_rotation(cfg: SuiteConfig) -> dict:
    rows = []
    for rot in cfg.rotations:
        res = _jointed_run(400e9, lr=cfg.rotation_lr, rotation_deg=rot)
        rows.append({"rotation_deg": rot, "lr": cfg.rotation_lr, **_strip(res)})
        log.info("rotation %g: T %.5f vs VWS %.5f", rot, res["T_dlsm"], res["T_vws"])
    Ts = np.array([r["T_dlsm"] for r in rows])
    return {
        "rows": rows,
        "spread": float((Ts.max() - Ts.min()) / Ts.mean()),
        "paper": {"0": 0.6558, "15": 0.6518, "30": 0.6522, "45": 0.6552},
    }


def study_rotated_shares(cfg: SuiteConfig) -> dict:
    """|T1| of the Table 1 joint on rotated lattices at ``rotated_lr``, per-particle shares
    (``[solver] joint_shares = "balanced"``) and the provisional ones ("area"), on periodic columns
    and between roller faces. Two errors: the peak ratio against VWS as in Table 1 (lattice
    dispersion over the column included), and the joint's alone, against the same column without
    the joint whose transmitted record went through the exact joint (:func:`cases.joint_filtered`)."""
    kn = 400e9
    rows = []
    for width in cfg.rotated_columns:
        for rot in cfg.rotated_angles:
            intact = None
            for shares in cfg.rotated_shares:
                scene, info = cases.rotated_joint_scene(kn, rot, cfg.rotated_lr, width, shares)
                lay = info["layout"]
                if intact is None:
                    ri = _run(cases.intact_twin(scene))
                    intact = -ri.probes["transmitted"]["velocity"][:, 1]
                r = _run(scene)
                T, _, ref, v_tr, _ = cases.jointed_transmission(r.time, r.probes, lay, kn, lay.length)
                v_ref = cases.joint_filtered(r.time, intact, kn)
                summ = r.summary
                rows.append(
                    {
                        "rotation_deg": rot,
                        "rotation_exact_deg": scene["lattice"]["rotation_deg"],
                        "column": "periodic" if width == 0 else "roller",
                        "width_d": width if width else scene["domain"]["box"][1][0] / info["d"],
                        "shares": shares,
                        "lr": cfg.rotated_lr,
                        "T_dlsm": T,
                        "T_vws": ref.T,
                        "T_error": T / ref.T - 1.0,
                        "joint_error": float(np.abs(v_tr).max() / np.abs(v_ref).max() - 1.0),
                        "joint_l2": _rel_l2(v_tr, v_ref),
                        "shares_solved": summ.get("joint_shares_solved"),
                        "shares_kept": summ.get("joint_shares_kept"),
                        "n_particles": summ["n_particles"],
                        "n_steps": summ["n_steps"],
                        "total_wall_s": summ["total_wall_s"],
                    }
                )
                log.info("rotated %g deg, %s %s: joint error %+.3f %%", rot, rows[-1]["column"], shares,
                         100 * rows[-1]["joint_error"])  # fmt: skip
    return {"rows": rows, "kn_Pa_per_m": kn, "lr": cfg.rotated_lr}


def study_joint_set(cfg: SuiteConfig) -> dict:
    rows = []
    wavelength = Cp / cases.F_PAPER
    for N in cfg.joint_counts:
        for xi in cfg.xis:
            res = _jointed_run(1000e9, N, xi * wavelength, lr=cfg.joint_set_lr)
            rows.append({"N": N, "xi": xi, "lr": cfg.joint_set_lr, **_strip(res)})
            log.info("joint set N=%d xi=%g: T %.5f vs VWS %.5f", N, xi, res["T_dlsm"], res["T_vws"])
    return {"rows": rows}


def study_waveforms(cfg: SuiteConfig) -> dict:
    lr = cfg.joint_set_lr
    wavelength = Cp / cases.F_PAPER
    out = {}
    for key, N in (("fig8", 1), ("fig10", 8)):
        res = _jointed_run(2000e9, N, 0.2 * wavelength, lr=lr, tail_pulses=4.0)
        out[key] = {
            "N": N,
            "xi": 0.2 if N > 1 else None,
            "kn_Pa_per_m": 2000e9,
            "lr": lr,
            **_strip(res),
            "series": {"time": res["time"], "dlsm": res["v_transmitted"], "vws": res["v_vws"]},
        }
        log.info("waveform %s: L2 %.3g%%", key, 100 * res["waveform_l2"])
    return out


# --------------------------------------------------------------------------- joint laws with state
def _bb_run(cfg: SuiteConfig, amplitude: float, n_joints: int = 1, xi: float = 0.0) -> dict:
    from dlsm_plugin.analytic.nonlinear_p import BartonBandis

    kn = cases.stiffness_for_Kn(cfg.bb_Kn)
    spacing = xi * Cp / cases.F_PAPER
    scene, info = cases.barton_bandis_scene(kn, cfg.bb_max_closure, amplitude, n_joints, spacing, cfg.bb_lr)
    r = _run(scene)
    lay = info["layout"]
    law = BartonBandis(kn, cfg.bb_max_closure)
    t0 = time.perf_counter()
    T, inc, ref, v_tr, v_ref = cases.barton_bandis_transmission(r.time, r.probes, lay, law, amplitude, lay.length)
    ref_s = time.perf_counter() - t0
    closure = r.probes["joint1"]["closure"]
    return {
        "N": n_joints,
        "xi": xi if n_joints > 1 else None,
        "amplitude": amplitude,
        "lr": cfg.bb_lr,
        "kn_Pa_per_m": kn,
        "max_closure": cfg.bb_max_closure,
        "T_dlsm": T,
        "T_ref": ref.T,
        "T_error": T / ref.T - 1.0,
        "T_linear": vws.transmitted_transient(HalfSine(cases.F_PAPER), ref.dt, kn, np.arange(n_joints) * spacing).T,
        "incident_peak": inc,
        "closure_max_dlsm": float(closure.max()),
        "closure_max_ref": float(ref.jump[0].max()),
        "closure_max_error": float(closure.max() / ref.jump[0].max() - 1.0),
        "waveform_l2": _rel_l2(v_tr, v_ref),
        "n_particles": r.summary["n_particles"],
        "n_steps": r.summary["n_steps"],
        "wall_s": r.summary["wall_time_s"],
        "total_wall_s": r.summary["total_wall_s"],
        "reference_s": ref_s,
        "series": {"time": r.time, "dlsm": v_tr, "ref": v_ref},
    }


def study_barton_bandis(cfg: SuiteConfig) -> dict:
    from dlsm_plugin.analytic.nonlinear_p import BartonBandis, p_transient

    rows = [_bb_run(cfg, a) for a in cfg.bb_amplitudes]
    for r in rows:
        log.info("barton-bandis a=%g: T %.5f vs %.5f", r["amplitude"], r["T_dlsm"], r["T_ref"])
    n, xi, a = cfg.bb_set
    joint_set = _bb_run(cfg, a, int(n), xi)
    log.info("barton-bandis N=%d: T %.5f vs %.5f", n, joint_set["T_dlsm"], joint_set["T_ref"])
    # the reference's curve T(amplitude) for the plot
    kn = cases.stiffness_for_Kn(cfg.bb_Kn)
    amps = np.geomspace(min(cfg.bb_amplitudes) / 3, 3 * max(cfg.bb_amplitudes), 13)
    law = BartonBandis(kn, cfg.bb_max_closure)
    curve = [p_transient(HalfSine(cases.F_PAPER, float(x)), 1 / (1000 * cases.F_PAPER), law, [0.0]).T for x in amps]
    Ts = [r["T_dlsm"] for r in rows]
    return {
        "rows": [_strip(r) for r in rows],
        "joint_set": _strip(joint_set),
        "T_change": float(max(Ts) / min(Ts) - 1.0),
        "T_linear": rows[0]["T_linear"],
        "curve": {"amplitude": amps.tolist(), "T_ref": [float(t) for t in curve]},
        "series": {f"a{r['amplitude']:g}": r["series"] for r in rows} | {"set": joint_set["series"]},
    }


def study_coulomb(cfg: SuiteConfig) -> dict:
    from dlsm_plugin.analytic.coulomb_s import Coulomb

    ks = cfg.coulomb_Ks * 2 * np.pi * cases.F_PAPER * PAPER_ROCK.Zs
    rows, series = [], {}
    for sn in cfg.coulomb_normal_stress:
        scene, info = cases.coulomb_scene(ks, sn, cfg.coulomb_friction_deg, cfg.coulomb_amplitude, cfg.coulomb_lr)
        r = _run(scene)
        lay = info["layout"]
        law = Coulomb(ks, sn, cfg.coulomb_friction_deg)
        t0 = time.perf_counter()
        T, inc, slip, ref, v_tr, v_ref, hist = cases.coulomb_transmission(
            r.time, r.probes, lay, law, cfg.coulomb_amplitude, lay.length
        )
        ref_s = time.perf_counter() - t0
        slip_ref = float(ref.slip[0][-1])
        rows.append(
            {
                "normal_stress": sn,
                "strength": law.strength,
                "ks_Pa_per_m": ks,
                "amplitude": cfg.coulomb_amplitude,
                "lr": cfg.coulomb_lr,
                "slips": slip_ref > 0.0,
                "T_dlsm": T,
                "T_ref": ref.T,
                "T_error": T / ref.T - 1.0,
                "slip_dlsm": slip,
                "slip_ref": slip_ref,
                # the S wave leaves the joint's normal stress at its initial value (to round-off)
                "normal_stress_drift": float(np.abs(r.probes["joint"]["normal_stress"] / sn - 1.0).max()),
                "dissipated_fraction_ref": ref.energy["dissipated"] / ref.energy["incident"],
                "waveform_l2": _rel_l2(v_tr, v_ref),
                "incident_peak": inc,
                "n_particles": r.summary["n_particles"],
                "n_steps": r.summary["n_steps"],
                "wall_s": r.summary["wall_time_s"],
                "total_wall_s": r.summary["total_wall_s"],
                "reference_s": ref_s,
            }
        )
        t_ref = ref.time + (lay.length - lay.joints[0]) / PAPER_ROCK.Cs  # the joint's time on the model's clock
        series[f"sn{sn:g}"] = {
            "time": r.time,
            "dlsm": v_tr,
            "ref": v_ref,
            "slip": hist,
            "slip_ref": np.interp(r.time, t_ref, ref.slip[0], left=0.0),
        }
        log.info("coulomb sigma_n=%g: T %.5f vs %.5f, slip %.4g vs %.4g", sn, T, ref.T, slip, slip_ref)
    scale = max(abs(r["slip_ref"]) for r in rows) or 1.0
    for r in rows:  # relative to the slipping case's slip where the reference does not slip
        r["slip_error"] = (r["slip_dlsm"] - r["slip_ref"]) / (abs(r["slip_ref"]) if r["slip_ref"] else scale)
    return {"rows": rows, "series": series}


# --------------------------------------------------------------------------- oblique incidence
def _oblique_run(theta: float, lr: float, kn: float, ks: float) -> tuple[list[dict], dict]:
    """One slab run at ``theta`` (deg) and lr: the rows of its probe lines and its waveforms."""
    d = lr * Cp / cases.F_PAPER
    slab = oblique_cases.oblique_slab(theta, d)
    r = _run(oblique_cases.oblique_scene(slab, kn, ks))
    res = oblique_cases.oblique_transmission(r.time, r.probes, slab, kn, ks)
    model = {
        "theta_deg": theta,
        "lr": lr,
        "d": d,
        "width_m": slab.width,
        "height_m": slab.height,
        "n_particles": r.summary["n_particles"],
        "n_steps": r.summary["n_steps"],
        "wall_s": r.summary["wall_time_s"],
        "total_wall_s": r.summary["total_wall_s"],
        "incident_peak": res["incident_peak"],
        "side_slack_s": float(np.min(oblique_cases.side_slack(slab))),
    }
    rows = [{**model, **{k: v for k, v in line.items() if k != "series"}} for line in res["lines"]]
    return rows, res["lines"][-1]["series"]


def study_oblique(cfg: SuiteConfig) -> dict:
    rows, series = [], {}
    for theta, lr in [(a, cfg.oblique_lr) for a in cfg.oblique_angles] + list(cfg.oblique_fine):
        got, s = _oblique_run(theta, lr, cfg.oblique_kn, cfg.oblique_ks)
        rows += got
        if lr == cfg.oblique_lr:
            series[f"{theta:g}"] = s
        for r in got:
            log.info(
                "oblique %g deg lr=1/%d line %d d: P %+.3f%% S %+.3f%%",
                theta,
                round(1 / lr),
                r["line_d"],
                100 * r["P_error"],
                100 * r["S_error"],
            )
    return {
        "rows": rows,
        "kn_Pa_per_m": cfg.oblique_kn,
        "ks_Pa_per_m": cfg.oblique_ks,
        "lr": cfg.oblique_lr,
        "curve": oblique_curve(cfg.oblique_kn, cfg.oblique_ks),
        "series": series,
    }


def oblique_curve(kn: float, ks: float, angles=tuple(range(0, 90, 5))) -> dict:
    """Schoenberg's peak ratios of the 20 kHz half-sine against the angle of incidence (signed
    transmitted P and SV; reflected P and SV), for the report's plot."""
    from dlsm_plugin.analytic.oblique import oblique_transient

    out: dict = {"theta_deg": list(map(float, angles)), "T_P": [], "T_S": [], "R_P": [], "R_S": []}
    for a in angles:
        ref = oblique_transient(HalfSine(cases.F_PAPER), 1e-7, kn, ks, wave="p", incidence_deg=a)
        peak_in = float(np.abs(ref.incident).max())
        for key, wave in (("T_P", ref.transmitted_p), ("T_S", ref.transmitted_s)):
            out[key].append(float(wave[np.argmax(np.abs(wave))]) / peak_in)
        out["R_P"].append(ref.peaks["reflected_p"])
        out["R_S"].append(ref.peaks["reflected_s"])
    return out


STUDIES = {
    "intact_lr": study_intact_lr,
    "single_joint": study_single_joint,
    "rotation": study_rotation,
    "joint_set": study_joint_set,
    "waveforms": study_waveforms,
    "barton_bandis": study_barton_bandis,
    "coulomb": study_coulomb,
    "oblique": study_oblique,
    "rotated_shares": study_rotated_shares,
}


def run_suite(cfg: SuiteConfig, only: tuple[str, ...] | None = None, progress=None) -> dict:
    results = {"config": {k: v for k, v in cfg.__dict__.items()}, "studies": {}, "wall_s": {}}
    for name, fn in STUDIES.items():
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        if progress:
            progress(f"{name} ...")
        results["studies"][name] = fn(cfg)
        results["wall_s"][name] = time.perf_counter() - t0
        if progress:
            progress(f"{name} done in {results['wall_s'][name]:.1f} s")
    return results


__all__ = [
    "STUDIES",
    "SuiteConfig",
    "oblique_curve",
    "run_suite",
    "study_barton_bandis",
    "study_coulomb",
    "study_intact_lr",
    "study_joint_set",
    "study_oblique",
    "study_rotated_shares",
    "study_rotation",
    "study_single_joint",
    "study_waveforms",
]
