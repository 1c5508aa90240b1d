"""What every reference of ``dlsm vws`` shares: the rock, the pulse, the joint set and the step
from the parsed arguments, and the summary keys they all report."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dlsm_plugin.analytic import vws
from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.material import Material
from dlsm_plugin.sources.pulses import Pulse, make_pulse

#: Default samples per period 1/f of the pulse frequency (1000 per half-sine): the peak ratio of
#: the paper's Table 1 case changes by < 1e-6 between 2000 and 8000 samples per period.
SAMPLES_PER_PERIOD = 2000


def material_of(args) -> Material:
    """The rock of ``--density``, ``--youngs-modulus``, ``--poisson-ratio``."""
    return Material(density=args.density, youngs_modulus=args.youngs_modulus, poisson_ratio=args.poisson_ratio)


@dataclass(frozen=True)
class Setup:
    """What every reference shares: the rock, the pulse, the joint set and the sampling."""

    material: Material
    pulse: Pulse
    frequency: float | None
    joints: int
    spacing: float | None
    xi: float | None
    wavelength: float | None
    dt: float
    positions: np.ndarray


def setup(args, speed: float) -> Setup:
    """Pulse, joint positions and step from ``args``; ``xi`` is spacing / wavelength with the
    wavelength speed / f of the incident wave (Cp for P, Cs for S)."""
    material = material_of(args)
    n = vws._check_int("--joints", args.joints, 1)
    pulse = make_pulse(
        args.pulse,
        frequency=args.frequency,
        amplitude=args.amplitude,
        cycles=args.cycles,
        file=args.pulse_file,
        key="vws",
    )
    f = getattr(pulse, "frequency", 0.0) or None
    if args.xi is not None and args.spacing is not None:
        raise SceneError("--xi/--spacing", f"{args.xi}/{args.spacing}", "give one of them, not both")
    lam = vws.wavelength(f, speed) if f else None
    if args.xi is not None:
        if f is None:
            raise SceneError("--frequency", None, "--xi needs a pulse frequency > 0 (Hz)")
        spacing = vws.spacing_from_xi(args.xi, f, speed)
    elif args.spacing is not None:
        spacing = require_range("--spacing", args.spacing, 0.0, None)
    elif n > 1:
        raise SceneError("--xi/--spacing", None, f"{n} joints need --xi > 0 or --spacing > 0 (m)")
    else:
        spacing = None
    xi = spacing / lam if (spacing is not None and lam) else None
    if args.dt is not None:
        dt = require_range("--dt", args.dt, 0.0, None)
    else:
        dt = 1.0 / (SAMPLES_PER_PERIOD * f) if f else pulse.duration / (SAMPLES_PER_PERIOD / 2)
    return Setup(material, pulse, f, n, spacing, xi, lam, dt, vws.joint_set_positions(n, spacing))


def material_summary(material: Material) -> dict:
    return {
        "density": material.density,
        "youngs_modulus": material.youngs_modulus,
        "poisson_ratio": material.poisson_ratio,
        "Cp": material.Cp,
        "Z": material.Z,
        "Cs": material.Cs,
        "Zs": material.Zs,
    }


def common_summary(args, st: Setup) -> dict:
    """The keys every reference's JSON has."""
    return {
        "wave": args.wave,
        "law": args.law,
        "incidence_deg": float(args.incidence_deg),
        "joints": st.joints,
        "spacing": st.spacing,
        "xi": st.xi,
        "wavelength": st.wavelength,
        "frequency": st.frequency,
        "pulse": args.pulse,
        "amplitude": args.amplitude,
        "dt": st.dt,
    }


def linear_result(args, st: Setup, res: vws.VWSResult, material: Material, name: str, k: float, Z: float):
    """(columns, summary) of a linear VWS result: P (``name`` "kn", Z = rho Cp) or S ("ks", the
    S impedance along the normal); the normalised stiffness k / (omega Z) is ``Kn`` or ``Ks``."""
    f = st.frequency
    K = vws.normalized_stiffness(k, f, Z) if f else None
    summary = {
        "T": res.T,
        "R": res.R,
        name.capitalize(): K,
        "T1_harmonic": vws.t1_harmonic(K) if K is not None else None,
        name: k,
        **common_summary(args, st),
        "observe_offset": res.observe_offset,
        "delay": res.delay,
        "wrap_error": res.wrap_error,
        "material": material_summary(material),
        "out": None,
    }
    columns = {"time": res.time, "incident": res.incident, "transmitted": res.transmitted, "reflected": res.reflected}
    return columns, summary


__all__ = ["SAMPLES_PER_PERIOD", "Setup", "common_summary", "linear_result", "material_of", "material_summary", "setup"]
