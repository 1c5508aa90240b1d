"""``dlsm vws``: the analytic references of joint transmission from the command line.

Examples (the paper's Fig 9 case at xi = 0.2; a Barton-Bandis joint set; a Coulomb joint under an
S wave; an oblique P wave on one joint)::

    dlsm vws --kn 1000e9 --joints 8 --xi 0.2 --frequency 20e3 --pulse half-sine --json
    dlsm vws --law barton-bandis --kn 1e12 --max-closure 1e-5 --amplitude 5 --joints 4 --xi 0.2 --frequency 20e3
    dlsm vws --wave sv --law coulomb --ks 400e9 --normal-stress 2e6 --friction-angle-deg 30 --frequency 20e3
    dlsm vws --wave p --incidence-deg 40 --kn 1000e9 --ks 400e9 --frequency 20e3 --json

With the defaults (``--wave p --law linear --incidence-deg 0``) it is the linear VWS solution
(frequency domain, :mod:`dlsm_plugin.analytic.vws`); the other references are in
:mod:`dlsm_plugin.cli.vws_modes` (the shared set-up in :mod:`dlsm_plugin.cli.vws_setup`). Register with :func:`add_parser` on an argparse subparsers
object; :func:`run` returns the exit code (0 success, 2 for a bad value, reported as
``error: <option> = <value>: <what is allowed>`` on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dlsm_plugin.analytic import vws
from dlsm_plugin.cli.vws_setup import SAMPLES_PER_PERIOD
from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.io.files import atomic_path
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.sources.pulses import pulse_names

#: Incident waves and joint laws of ``--wave`` and ``--law``.
WAVES = ("p", "sv", "sh")
LAWS = ("linear", "barton-bandis", "coulomb")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``vws`` subcommand on ``subparsers`` and return its parser."""
    p = subparsers.add_parser(
        "vws",
        help="analytic references: waves across joints (VWS, nonlinear, Coulomb, oblique)",
        description="Analytic references of plane waves across joints. Default: the virtual wave source "
        "solution, a normally incident P wave across N parallel linear-elastic joints (displacement "
        "discontinuity), all multiple reflections. --law barton-bandis: nonlinear normal closure (time "
        "domain); --wave sv/sh --law linear|coulomb: S waves across linear or Coulomb joints; --wave p|sv "
        "--incidence-deg > 0: oblique incidence on one linear joint with mode conversion (Schoenberg).",
    )
    p.add_argument(
        "--kn", type=float, default=None, help="joint normal stiffness (Pa/m; initial one for barton-bandis)"
    )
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
    g = p.add_argument_group("waves and joint laws (default: P wave, linear joints, normal incidence)")
    g.add_argument("--wave", default="p", help="incident wave: p, sv or sh (S polarised along the joints)")
    g.add_argument(
        "--incidence-deg", type=float, default=0.0, help="angle from the joint normal (deg), 0 <= value < 90"
    )
    g.add_argument("--law", default="linear", help="joint law: linear, barton-bandis (P) or coulomb (S)")
    g.add_argument("--ks", type=float, default=None, help="joint shear stiffness (Pa/m): S waves, oblique incidence")
    g.add_argument("--max-closure", type=float, default=None, help="barton-bandis maximum closure (m)")
    g.add_argument(
        "--tensile-strength", type=float, default=None, help="barton-bandis tension (Pa) at which the joint breaks"
    )
    g.add_argument("--normal-stress", type=float, default=None, help="coulomb normal stress (Pa, compressive)")
    g.add_argument("--friction-angle-deg", type=float, default=None, help="coulomb friction angle (deg)")
    g.add_argument("--cohesion", type=float, default=None, help="coulomb cohesion (Pa), default 0")
    g.add_argument("--dilation-angle-deg", type=float, default=None, help="coulomb dilation angle: only 0")
    p.set_defaults(func=run)
    return p


def mode_of(args) -> str:
    """The reference ``args`` ask for: "vws" (linear P, frequency domain), "nonlinear-p",
    "linear-s", "coulomb-s" or "oblique"; SceneError naming the option for a wave or law that
    does not fit."""
    if args.wave not in WAVES:
        raise SceneError("--wave", args.wave, f"allowed {', '.join(WAVES)}")
    if args.law not in LAWS:
        raise SceneError("--law", args.law, f"allowed {', '.join(LAWS)}")
    theta = require_range("--incidence-deg", args.incidence_deg, 0.0, 90.0, lo_open=False)
    if args.wave in ("p", "sv") and theta > 0.0:
        if args.law != "linear":
            raise SceneError("--law", args.law, "oblique P or SV incidence (--incidence-deg > 0): allowed linear")
        return "oblique"
    if args.wave == "p":
        if args.law == "coulomb":
            raise SceneError("--law", args.law, "for --wave p: allowed linear, barton-bandis (coulomb is for sv, sh)")
        return "vws" if args.law == "linear" else "nonlinear-p"
    if args.law == "barton-bandis":
        raise SceneError("--law", args.law, f"for --wave {args.wave}: allowed linear, coulomb (barton-bandis is for p)")
    return "linear-s" if args.law == "linear" else "coulomb-s"


#: The options each reference reads (beyond the pulse, material, joints and output ones).
_OPTIONS = {
    "vws": ("kn", "observe_offset"),
    "nonlinear-p": ("kn", "max_closure", "tensile_strength"),
    "linear-s": ("ks", "observe_offset"),
    "coulomb-s": ("ks", "normal_stress", "friction_angle_deg", "cohesion", "dilation_angle_deg"),
    "oblique": ("kn", "ks"),
}
_UNSET = {"observe_offset": 0.0}


def refuse_unused(args, mode: str) -> None:
    """SceneError for an option the chosen reference does not read (it would be ignored)."""
    used = _OPTIONS[mode]
    for name in (
        "kn",
        "ks",
        "max_closure",
        "tensile_strength",
        "normal_stress",
        "friction_angle_deg",
        "cohesion",
        "dilation_angle_deg",
        "observe_offset",
    ):
        value = getattr(args, name)
        if name not in used and value is not None and value != _UNSET.get(name):
            opt = "--" + name.replace("_", "-")
            raise SceneError(
                opt,
                value,
                f"not used by --wave {args.wave} --law {args.law} at --incidence-deg "
                f"{args.incidence_deg:g}; options there: {', '.join('--' + u.replace('_', '-') for u in used)}",
            )


def _solve(args):
    """(columns for --out, the JSON summary) of the reference ``args`` ask for."""
    mode = mode_of(args)
    refuse_unused(args, mode)
    from dlsm_plugin.cli import vws_modes  # the references load their modules (SciPy) on use

    columns, summary = vws_modes.SOLVERS[mode](args)
    summary["mode"] = mode
    return columns, summary


def write_waveforms(path, res: vws.VWSResult, meta: dict | None = None) -> Path:
    """Write time, incident, transmitted, reflected of a VWS result to ``path`` (.csv or .h5)."""
    columns = {"time": res.time, "incident": res.incident, "transmitted": res.transmitted, "reflected": res.reflected}
    return write_columns(path, columns, meta)


def write_columns(path, columns: dict, meta: dict | None = None) -> Path:
    """Write the named columns (equal lengths) to ``path`` (.csv or .h5/.hdf5), atomically
    (:func:`dlsm_plugin.io.files.atomic_path`: a reader never sees a half-written file); the
    scalar entries of ``meta`` go to the CSV's first line or the HDF5 attributes."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".csv", ".h5", ".hdf5"):
        raise SceneError("--out", str(path), "allowed extensions: .csv, .h5, .hdf5")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise SceneError("--out", str(path), "the folder must exist")
    names = list(columns)
    cols = np.column_stack([np.asarray(columns[k], dtype=float) for k in names])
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
                header=head + "\n" + ",".join(names),
            )
        else:
            import h5py

            with h5py.File(tmp, "w") as h5:
                for name, col in zip(names, cols.T):
                    h5.create_dataset(name, data=col)
                for k, v in flat.items():
                    h5.attrs[k] = v
    return path


def _fmt(v, spec=".6g"):
    return "-" if v is None else format(v, spec)


def run(args) -> int:
    """Run ``dlsm vws`` with parsed ``args``; print JSON or a summary; return the exit code."""
    try:
        columns, summary = _solve(args)
        if args.out:
            meta = {k: v for k, v in summary.items() if not isinstance(v, dict)}
            summary["out"] = str(write_columns(args.out, columns, meta))
    except SceneError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2))
    elif summary["mode"] == "vws":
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
    else:
        from dlsm_plugin.cli import vws_modes

        vws_modes.print_summary(summary)
    return 0


__all__ = ["LAWS", "SAMPLES_PER_PERIOD", "WAVES", "add_parser", "mode_of", "run", "write_columns", "write_waveforms"]
