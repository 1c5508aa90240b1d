"""The references of ``dlsm vws``: each takes the parsed arguments and returns (columns for
``--out``, the JSON summary).

* ``vws``: P wave across N linear joints (:func:`dlsm_plugin.analytic.vws.transmitted_transient`),
  the command's original form;
* ``nonlinear-p``: P wave across N Barton-Bandis joints (:mod:`dlsm_plugin.analytic.nonlinear_p`);
* ``linear-s``: S (or SH at an angle) across N linear joints (:func:`dlsm_plugin.analytic.vws.shear_transient`);
* ``coulomb-s``: S (SH) across N Coulomb joints (:mod:`dlsm_plugin.analytic.coulomb_s`);
* ``oblique``: P or SV at an angle on one linear joint (:mod:`dlsm_plugin.analytic.oblique`).

Every value is checked under its option's name (``--max-closure = -1.0: allowed 0 < value``)
before anything is computed.
"""

from __future__ import annotations

import math

import numpy as np

from dlsm_plugin.analytic import oblique, vws
from dlsm_plugin.analytic.characteristics import JointTransient
from dlsm_plugin.analytic.coulomb_s import Coulomb, s_transient
from dlsm_plugin.analytic.nonlinear_p import BartonBandis, p_transient
from dlsm_plugin.cli.vws_setup import Setup, common_summary, linear_result, material_of, material_summary, setup
from dlsm_plugin.errors import SceneError, require_range

__all__ = ["SOLVERS", "print_summary"]


def _need(args, name: str, what: str, lo_open: bool = True) -> float:
    """The option ``--name`` (> 0, or >= 0 with lo_open=False); SceneError if missing or out of range."""
    opt = "--" + name.replace("_", "-")
    value = getattr(args, name)
    allowed = f"allowed 0 {'<' if lo_open else '<='} value ({what})"
    if value is None:
        raise SceneError(opt, None, f"needed for --wave {args.wave} --law {args.law}: {allowed}")
    return require_range(opt, value, 0.0, None, lo_open=lo_open)


def _time_domain_summary(args, st: Setup, res: JointTransient, linear) -> dict:
    """The keys of the time-domain references; ``linear`` is the linear reference's result for
    the same initial stiffness (its peak ratios as ``T_linear``, ``R_linear``)."""
    return {
        "T": res.T,
        "R": res.R,
        "T_linear": linear.T,
        "R_linear": linear.R,
        **common_summary(args, st),
        "delay": res.delay,
        "step": res.step,
        "delays_on_grid": res.delays_on_grid,
        "events": res.events,
        "energy": res.energy,
        "energy_balance": res.energy["balance"],
    }


def _joint_columns(res: JointTransient, names: tuple[str, ...]) -> dict:
    """The waves and, per joint j = 1..N, ``names`` for its stress, jump and slip histories
    (as many of them as names are given)."""
    cols = {"time": res.time, "incident": res.incident, "transmitted": res.transmitted, "reflected": res.reflected}
    for j in range(res.stress.shape[0]):
        for name, data in zip(names, (res.stress, res.jump, res.slip)):
            cols[f"{name}_{j + 1}"] = data[j]
    return cols


def solve_vws(args):
    """The linear P reference (VWS, frequency domain): the command's original form."""
    material = material_of(args)
    kn = require_range("--kn", args.kn, 0.0, None) if args.kn is not None else None
    if kn is None:
        raise SceneError("--kn", None, "needed for --wave p: allowed 0 < value (Pa/m)")
    st = setup(args, material.Cp)
    res = vws.transmitted_transient(
        st.pulse, st.dt, kn, st.positions, material, observe_offset=args.observe_offset, t_end=args.t_end
    )
    return linear_result(args, st, res, material, "kn", kn, material.Z)


def solve_nonlinear_p(args):
    """P wave across N Barton-Bandis joints (time domain)."""
    material = material_of(args)
    kn = _need(args, "kn", "Pa/m, the initial stiffness")
    dm = _need(args, "max_closure", "m")
    ts = None if args.tensile_strength is None else _need(args, "tensile_strength", "Pa", lo_open=False)
    st = setup(args, material.Cp)
    res = p_transient(st.pulse, st.dt, BartonBandis(kn, dm, ts), st.positions, material, t_end=args.t_end)
    lin = vws.transmitted_transient(st.pulse, st.dt, kn, st.positions, material, t_end=res.time[-1])
    summary = {
        **_time_domain_summary(args, st, res, lin),
        "kn": kn,
        "max_closure": dm,
        "tensile_strength": ts,
        "max_closure_ratio": float(np.max(res.jump)) / dm,
        "peak_stress": float(np.max(res.stress)),
        "material": material_summary(material),
        "out": None,
    }
    return _joint_columns(res, ("stress", "closure")), summary


def _shear_geometry(args, material):
    theta = require_range("--incidence-deg", args.incidence_deg, 0.0, 90.0, lo_open=False)
    return theta, material.Zs * math.cos(math.radians(theta))


def solve_linear_s(args):
    """S (SH at an angle) across N linear joints: the S form of VWS (frequency domain)."""
    material = material_of(args)
    ks = _need(args, "ks", "Pa/m")
    theta, Zs = _shear_geometry(args, material)
    st = setup(args, material.Cs)
    res = vws.shear_transient(
        st.pulse,
        st.dt,
        ks,
        st.positions,
        material,
        incidence_deg=theta,
        observe_offset=args.observe_offset,
        t_end=args.t_end,
    )
    return linear_result(args, st, res, material, "ks", ks, Zs)


def solve_coulomb_s(args):
    """S (SH at an angle) across N Coulomb joints (time domain)."""
    material = material_of(args)
    ks = _need(args, "ks", "Pa/m")
    sn = _need(args, "normal_stress", "Pa, compressive", lo_open=False)
    phi = _need(args, "friction_angle_deg", "deg", lo_open=False)
    require_range("--friction-angle-deg", phi, 0.0, 90.0, lo_open=False)
    c = 0.0 if args.cohesion is None else _need(args, "cohesion", "Pa", lo_open=False)
    psi = 0.0 if args.dilation_angle_deg is None else require_range("--dilation-angle-deg", args.dilation_angle_deg)
    if psi != 0.0:
        raise SceneError(
            "--dilation-angle-deg",
            psi,
            "only 0: dilation under a normally incident S wave radiates a P wave "
            "and changes the normal stress, which this reference excludes (docs/theory.md)",
        )
    theta, _ = _shear_geometry(args, material)
    st = setup(args, material.Cs)
    law = Coulomb(ks, sn, phi, c)
    res = s_transient(st.pulse, st.dt, law, st.positions, material, incidence_deg=theta, t_end=args.t_end)
    lin = vws.shear_transient(st.pulse, st.dt, ks, st.positions, material, incidence_deg=theta, t_end=res.time[-1])
    summary = {
        **_time_domain_summary(args, st, res, lin),
        "ks": ks,
        "normal_stress": sn,
        "friction_angle_deg": phi,
        "cohesion": c,
        "strength": law.strength,
        "peak_shear_stress": float(np.max(np.abs(res.stress))),
        "max_slip": float(np.max(np.abs(res.slip))),
        "material": material_summary(material),
        "out": None,
    }
    return _joint_columns(res, ("tau", "jump", "slip")), summary


def solve_oblique(args):
    """P or SV at an angle on one linear joint (frequency domain, mode conversion)."""
    material = material_of(args)
    kn = _need(args, "kn", "Pa/m")
    ks = _need(args, "ks", "Pa/m")
    if args.joints != 1:
        raise SceneError("--joints", args.joints, "oblique incidence (--incidence-deg > 0): allowed 1")
    crit = oblique.critical_angle(material)
    if args.wave == "sv" and args.incidence_deg >= crit:
        raise SceneError(
            "--incidence-deg",
            args.incidence_deg,
            f"--wave sv: allowed 0 <= value < {crit:.4g}, the critical angle asin(Cs/Cp), beyond which the "
            "converted P is evanescent (analytic.oblique.coefficients has it; the transient does not)",
        )
    st = setup(args, material.Cp if args.wave == "p" else material.Cs)
    res = oblique.oblique_transient(
        st.pulse, st.dt, kn, ks, material, wave=args.wave, incidence_deg=args.incidence_deg, t_end=args.t_end
    )
    coeff = None
    if st.frequency:
        c = oblique.coefficients(
            2 * math.pi * st.frequency, kn, ks, material, wave=args.wave, incidence_deg=args.incidence_deg
        )
        coeff = {
            name: {"abs": float(abs(v)), "phase_deg": float(np.degrees(np.angle(v)))}
            for name, v in zip(oblique.OUTPUTS, (c.reflected_p, c.reflected_s, c.transmitted_p, c.transmitted_s))
        }
        coeff["flux"] = float(c.flux())
    summary = {
        "peaks": res.peaks,
        "angles": res.angles,
        "critical_angle_deg": crit,
        "coefficients_at_frequency": coeff,
        "kn": kn,
        "ks": ks,
        **common_summary(args, st),
        "wrap_error": res.wrap_error,
        "material": material_summary(material),
        "out": None,
    }
    columns = {"time": res.time, "incident": res.incident}
    columns.update({k: getattr(res, k) for k in oblique.OUTPUTS})
    return columns, summary


SOLVERS = {
    "vws": solve_vws,
    "nonlinear-p": solve_nonlinear_p,
    "linear-s": solve_linear_s,
    "coulomb-s": solve_coulomb_s,
    "oblique": solve_oblique,
}


def _g(v, spec=".6g"):
    return "-" if v is None else format(v, spec)


def print_summary(s: dict) -> None:
    """The human-readable summary of a reference other than the linear P one."""
    mode = s["mode"]
    print(
        f"{mode}: --wave {s['wave']} --law {s['law']}, incidence {s['incidence_deg']:g} deg, {s['joints']} joint(s), "
        f"spacing = {_g(s['spacing'])} m; pulse {s['pulse']} f = {_g(s['frequency'])} Hz, amplitude {s['amplitude']:g} m/s"
    )
    if mode == "oblique":
        pk = s["peaks"]
        print(f"  angles: P {_g(s['angles']['p'], '.4g')} deg, S {_g(s['angles']['s'], '.4g')} deg")
        print(
            f"  peak ratios: reflected P {pk['reflected_p']:.6f}, S {pk['reflected_s']:.6f}; "
            f"transmitted P {pk['transmitted_p']:.6f}, S {pk['transmitted_s']:.6f}"
        )
    else:
        print(f"  peak ratio T = {s['T']:.6f}, R = {s['R']:.6f}", end="")
        if "T_linear" in s:
            print(f" (linear joint: T = {s['T_linear']:.6f}, R = {s['R_linear']:.6f})")
            print(
                f"  energy balance {s['energy_balance']:.2e}, dissipated {s['energy']['dissipated']:.6g} J/m^2, "
                f"{s['events']} branch changes"
            )
        else:
            print()
    if s["out"]:
        print(f"  waveforms written to {s['out']}")
