"""``dlsm vws``: the virtual wave source (VWS) analytical solution from the command line.

Example (the paper's Fig 9 case at xi = 0.2)::

    dlsm vws --kn 1000e9 --joints 8 --xi 0.2 --frequency 20e3 --pulse half-sine --json

Register with :func:`add_parser` on an argparse subparsers object; :func:`run` returns the exit
code (0 success, 2 for a bad value, reported as ``error: <message>`` on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dlsm_plugin.analytic import vws
from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.io.files import atomic_path
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.sources.pulses import make_pulse, pulse_names

#: Default samples per period 1/f of the pulse frequency (1000 per half-sine): the peak ratio of
#: the paper's Table 1 case changes by < 1e-6 between 2000 and 8000 samples per period.
SAMPLES_PER_PERIOD = 2000


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``vws`` subcommand on ``subparsers`` and return its parser."""
    p = subparsers.add_parser(
        "vws",
        help="analytical P-wave transmission across parallel joints (VWS)",
        description="Virtual wave source solution: normally incident P-wave across N parallel "
        "linear-elastic joints (displacement discontinuity), all multiple reflections.",
    )
    p.add_argument("--kn", type=float, required=True, help="joint normal stiffness (Pa/m)")
    p.add_argument("--joints", type=int, default=1, help="number of parallel joints (default 1)")
    p.add_argument("--xi", type=float, default=None, help="joint spacing / incident wavelength")
    p.add_argument("--spacing", type=float, default=None, help="joint spacing (m), instead of --xi")
    p.add_argument("--frequency", type=float, default=None, help="pulse frequency (Hz)")
    p.add_argument("--pulse", default="half-sine", help=f"incident pulse ({', '.join(pulse_names())})")
    p.add_argument("--pulse-file", default=None, help="CSV (time, value) for --pulse tabulated")
    p.add_argument("--amplitude", type=float, default=1.0, help="pulse amplitude (m/s), default 1")
    p.add_argument("--cycles", type=float, default=1.0, help="cycles of the sine pulse, default 1")
    p.add_argument("--density", type=float, default=PAPER_ROCK.density, help="rock density (kg/m^3)")
    p.add_argument("--youngs-modulus", type=float, default=PAPER_ROCK.youngs_modulus, help="rock Young's modulus (Pa)")
    p.add_argument("--poisson-ratio", type=float, default=PAPER_ROCK.poisson_ratio, help="rock Poisson's ratio")
    p.add_argument("--dt", type=float, default=None, help=f"sampling step (s); default 1/({SAMPLES_PER_PERIOD} f)")
    p.add_argument(
        "--observe-offset",
        type=float,
        default=0.0,
        help="observe the transmitted wave this far (m) after the last joint and the "
        "reflected wave this far before the first",
    )
    p.add_argument("--t-end", type=float, default=None, help="end of the output window (s)")
    p.add_argument("--out", default=None, help="write the waveforms to FILE (.csv or .h5)")
    p.add_argument("--json", action="store_true", help="print a JSON object")
    p.set_defaults(func=run)
    return p


def _solve(args):
    material = Material(density=args.density, youngs_modulus=args.youngs_modulus, poisson_ratio=args.poisson_ratio)
    n = vws._check_int("--joints", args.joints, 1)
    kn = require_range("--kn", args.kn, 0.0, None)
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
    lam = vws.wavelength(f, material.Cp) if f else None
    if args.xi is not None:
        if f is None:
            raise SceneError("--frequency", None, "--xi needs a pulse frequency > 0 (Hz)")
        spacing = vws.spacing_from_xi(args.xi, f, material.Cp)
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
    positions = vws.joint_set_positions(n, spacing)
    res = vws.transmitted_transient(
        pulse, dt, kn, positions, material, observe_offset=args.observe_offset, t_end=args.t_end
    )
    Kn = vws.normalized_stiffness(kn, f, material.Z) if f else None
    summary = {
        "T": res.T,
        "R": res.R,
        "Kn": Kn,
        "T1_harmonic": vws.t1_harmonic(Kn) if Kn is not None else None,
        "kn": kn,
        "joints": n,
        "spacing": spacing,
        "xi": xi,
        "wavelength": lam,
        "frequency": f,
        "pulse": args.pulse,
        "amplitude": args.amplitude,
        "dt": dt,
        "observe_offset": res.observe_offset,
        "delay": res.delay,
        "wrap_error": res.wrap_error,
        "material": {
            "density": material.density,
            "youngs_modulus": material.youngs_modulus,
            "poisson_ratio": material.poisson_ratio,
            "Cp": material.Cp,
            "Z": material.Z,
        },
        "out": None,
    }
    return res, summary


def write_waveforms(path, res: vws.VWSResult, meta: dict | None = None) -> Path:
    """Write time, incident, transmitted, reflected to ``path`` (.csv or .h5/.hdf5), atomically
    (:func:`dlsm_plugin.io.files.atomic_path`: a reader never sees a half-written file)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".csv", ".h5", ".hdf5"):
        raise SceneError("--out", str(path), "allowed extensions: .csv, .h5, .hdf5")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise SceneError("--out", str(path), "the folder must exist")
    cols = np.column_stack([res.time, res.incident, res.transmitted, res.reflected])
    flat = {k: v for k, v in (meta or {}).items() if isinstance(v, (int, float, str)) and v is not None}
    with atomic_path(path) as tmp:
        if ext == ".csv":
            head = "# dlsm vws " + " ".join(f"{k}={v}" for k, v in flat.items())
            np.savetxt(
                tmp,
                cols,
                delimiter=",",
                fmt="%.12e",
                comments="",
                header=head + "\ntime,incident,transmitted,reflected",
            )
        else:
            import h5py

            with h5py.File(tmp, "w") as h5:
                for name, col in zip(("time", "incident", "transmitted", "reflected"), cols.T):
                    h5.create_dataset(name, data=col)
                for k, v in flat.items():
                    h5.attrs[k] = v
    return path


def _fmt(v, spec=".6g"):
    return "-" if v is None else format(v, spec)


def run(args) -> int:
    """Run ``dlsm vws`` with parsed ``args``; print JSON or a summary; return the exit code."""
    try:
        res, summary = _solve(args)
        if args.out:
            summary["out"] = str(write_waveforms(args.out, res, {k: v for k, v in summary.items() if k != "material"}))
    except SceneError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        s = summary
        print(
            f"VWS: {s['joints']} joint(s), kn = {s['kn']:.6g} Pa/m, spacing = {_fmt(s['spacing'])} m "
            f"(xi = {_fmt(s['xi'])}, wavelength = {_fmt(s['wavelength'])} m)"
        )
        print(
            f"  rock: Cp = {s['material']['Cp']:.6g} m/s, Z = {s['material']['Z']:.6g} kg/(m^2 s); "
            f"pulse {s['pulse']} f = {_fmt(s['frequency'])} Hz"
        )
        print(f"  Kn = {_fmt(s['Kn'])}, |T1| harmonic = {_fmt(s['T1_harmonic'])}")
        print(f"  peak ratio T = {s['T']:.6f}, R = {s['R']:.6f}")
        if s["out"]:
            print(f"  waveforms written to {s['out']}")
    return 0


__all__ = ["SAMPLES_PER_PERIOD", "add_parser", "run", "write_waveforms"]
