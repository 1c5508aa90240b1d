"""The validation suite behind ``dlsm validate``: the paper's section 4, DLSM against exact/VWS.

Studies (each returns rows of numbers; the report puts DLSM, the reference and the error side by side):
    intact_lr      Fig 5: intact column, transmitted half-sine vs the exact delayed pulse, error vs lr
    single_joint   Fig 7: |T1| vs Kn = kn/(omega Z), DLSM vs VWS (peak ratio) at lr = 1/420 and 1/100
    rotation       Table 1: |T1| at kn = 400 GPa/m for lattice rotations 0/15/30/45 deg
    joint_set      Fig 9: |TN| vs xi for N = 1, 2, 4, 8 at kn = 1000 GPa/m
    waveforms      Figs 8 and 10: transmitted waveforms at kn = 2000 GPa/m, 1 joint and 8 joints (xi = 0.2)
    oblique        beyond the paper: a P wave at 0/30/60 deg on one joint (kn = ks = 400 GPa/m), the
                   transmitted P and converted SV against Schoenberg's reference (oblique_cases.py)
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
    oblique_angles: tuple = (0.0, 30.0, 60.0)
    oblique_lr: float = 1 / 100
    oblique_fine: tuple = ((30.0, 1 / 200),)  # (angle, lr): the convergence check beside the bar
    oblique_kn: float = 400e9
    oblique_ks: float = 400e9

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
            oblique_angles=(0.0, 30.0),
            oblique_fine=(),
        )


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
    "oblique": study_oblique,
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
    "study_intact_lr",
    "study_joint_set",
    "study_oblique",
    "study_rotation",
    "study_single_joint",
    "study_waveforms",
]
