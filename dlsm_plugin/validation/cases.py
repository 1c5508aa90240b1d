"""Scene builders for the seed paper's validation cases (Zhu et al. 2011, section 4), and the
joint laws with state beyond it (Barton-Bandis P joints, Coulomb S joints).

All cases are plane waves along -y in the paper's rock, entering through an absorbing ymax face
(P waves; the Coulomb cases: S waves polarised along x).
"Model only what a scene needs": a normally incident plane wave is uniform across the column, so
the column is periodic in x and z and one lattice period wide: one particle per lattice plane for
an aligned lattice, and the smallest exact period d sqrt(a^2 + b^2) (tan theta = b/a) for a lattice
rotated about z (Table 1), which also removes the ragged side faces a rotated lattice has in a
roller box. Joints are placed halfway between lattice planes (where the cut bonds' compliance sits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.lattice.cubic import periodic_width
from dlsm_plugin.material import PAPER_ROCK

F_PAPER = 20e3  # Hz, the joint cases' half-sine
LR_PAPER = 1.0 / 420.0  # d / wavelength in the joint cases
D_PAPER = 0.5e-3  # m, particle diameter of the paper


def material_table(m=PAPER_ROCK) -> dict:
    return {"density": m.rho, "youngs_modulus": m.E, "poisson_ratio": m.nu}


def snap(y: float, d: float, half: bool = False) -> float:
    """Nearest lattice plane (or mid-plane) to y."""
    return (math.floor(y / d) + 0.5) * d if half else round(y / d) * d


@dataclass(frozen=True)
class ColumnLayout:
    """Positions along the column (m): probes, joints, box length."""

    length: float
    joints: tuple[float, ...]
    incident_probe: float
    transmitted_probe: float


def jointed_layout(
    n_joints: int, spacing: float, d: float, margin: float = 0.05, incident_gap: float = 0.1
) -> ColumnLayout:
    """ymin=0 | margin | transmitted probe | margin | joints (top first) | gap | incident probe | margin | source."""
    y_tr = snap(margin, d)
    y_last = snap(y_tr + margin, d, half=True)
    joints = tuple(y_last + k * snap(spacing, d) for k in range(n_joints))
    y_inc = snap(joints[-1] + incident_gap, d)
    length = snap(y_inc + margin, d)
    return ColumnLayout(length, joints, y_inc, y_tr)


def column_scene(
    length: float,
    d: float,
    pulse: dict,
    duration: float,
    probes: dict,
    joints=(),
    kn: float = 0.0,
    rotation_deg: float = 0.0,
) -> dict:
    """A periodic column along y, one lattice period wide, source on ymax, viscous ymin."""
    w, rotation_deg = periodic_width(rotation_deg, d)
    scene = {
        "material": material_table(),
        "lattice": {"kind": "cubic", "diameter": d, "rotation_deg": rotation_deg},
        "domain": {"box": [[0.0, 0.0, 0.0], [w, length, d]]},
        "source": {"face": "ymax", "quantity": "velocity", "amplitude": 1.0, **pulse},
        "boundaries": {
            "ymin": "viscous",
            "xmin": "periodic",
            "xmax": "periodic",
            "zmin": "periodic",
            "zmax": "periodic",
        },
        "probes": [{"name": n, "point": [w / 2, y, d / 2], "average": "plane"} for n, y in probes.items()],
        "time": {"duration": duration, "safety": 0.8},
    }
    if joints:
        scene["joints"] = [{"point": [0.0, y, 0.0], "normal": [0.0, 1.0, 0.0], "kn": kn, "ks": kn} for y in joints]
    return scene


def intact_scene(
    lr: float, d: float = D_PAPER, length: float = 0.4, n_probes: int = 7, pulse: str = "half-sine"
) -> tuple[dict, dict]:
    """The paper's Fig 4 column (0.4 m, d = 0.5 mm); the frequency sets lr = d / wavelength."""
    Cp = PAPER_ROCK.Cp
    f = lr * Cp / d
    L = snap(length, d)
    ys = {f"p{k + 1}": snap(L * (n_probes - k) / (n_probes + 1), d) for k in range(n_probes)}
    dur = (L - min(ys.values())) / Cp + (0.5 if pulse == "half-sine" else 1.0) / f + 2 * d / Cp
    return column_scene(L, d, {"pulse": pulse, "frequency": f}, dur, ys), {"frequency": f, "probes": ys, "length": L}


def jointed_scene(
    kn: float,
    n_joints: int = 1,
    spacing: float = 0.0,
    lr: float = LR_PAPER,
    rotation_deg: float = 0.0,
    tail_pulses: float = 1.5,
):
    """Half-sine at 20 kHz across ``n_joints`` joints of stiffness ``kn`` (Pa/m)."""
    Cp = PAPER_ROCK.Cp
    wavelength = Cp / F_PAPER
    d = lr * wavelength
    lay = jointed_layout(n_joints, spacing if n_joints > 1 else 0.0, d)
    pulse_dur = 0.5 / F_PAPER
    dur = (lay.length - lay.transmitted_probe) / Cp + (1.0 + tail_pulses) * pulse_dur
    probes = {"incident": lay.incident_probe, "transmitted": lay.transmitted_probe}
    scene = column_scene(
        lay.length,
        d,
        {"pulse": "half-sine", "frequency": F_PAPER},
        dur,
        probes,
        joints=lay.joints[::-1],
        kn=kn,
        rotation_deg=rotation_deg,
    )
    return scene, {"layout": lay, "d": d}


def _peak_ratio(time, v_inc, v_tr, lay: ColumnLayout, length: float, speed: float) -> tuple[float, float]:
    """(T, incident peak): the incident peak is taken before the joints' reflection reaches the
    incident probe (it arrives 2 gap / C after the incident pulse)."""
    gap = lay.incident_probe - lay.joints[-1]
    t_split = (length - lay.incident_probe) / speed + 0.5 / F_PAPER + 0.2 * gap / speed
    inc_peak = float(np.abs(v_inc[time < t_split]).max())
    return float(np.abs(v_tr).max()) / inc_peak, inc_peak


def _joint_positions(lay: ColumnLayout, length: float) -> tuple[list, np.ndarray]:
    """(the joints' y from the top, their positions along the propagation s = ymax - y)."""
    ys = sorted(lay.joints, reverse=True)
    return ys, np.array([length - y for y in ys])


def jointed_transmission(time: np.ndarray, probes: dict, lay: ColumnLayout, kn: float, length: float):
    """|T| of a jointed column run against VWS (paper section 4).

    ``probes`` has the "incident" and "transmitted" histories of a half-sine at F_PAPER from ymax =
    ``length``; the incident peak is taken before the joints' reflection reaches the incident
    probe (it arrives 2 gap / Cp after the incident pulse). Returns (T, incident peak, the VWS result,
    the transmitted velocity, the VWS transmitted velocity on ``time``)."""
    from dlsm_plugin.analytic import vws
    from dlsm_plugin.sources.pulses import HalfSine

    Cp = PAPER_ROCK.Cp
    v_inc = -probes["incident"]["velocity"][:, 1]
    v_tr = -probes["transmitted"]["velocity"][:, 1]
    T, inc_peak = _peak_ratio(time, v_inc, v_tr, lay, length, Cp)
    # VWS along the propagation coordinate s = ymax - y (first joint at the top)
    ys, pos = _joint_positions(lay, length)
    ref = vws.transmitted_transient(
        HalfSine(F_PAPER),
        time[1] - time[0],
        kn,
        pos,
        PAPER_ROCK,
        observe_offset=ys[-1] - lay.transmitted_probe,
        t_end=time[-1] + 1e-12,
    )
    t0 = pos[0] / Cp  # the incident pulse reaches the first joint
    v_ref = np.interp(time - t0, ref.time, ref.transmitted, left=0.0, right=0.0)
    return T, inc_peak, ref, v_tr, v_ref


def rotated_joint_scene(
    kn: float, rotation_deg: float, lr: float, roller_width_d: float = 0.0, shares: str = "balanced"
) -> tuple[dict, dict]:
    """The Table 1 column (one joint of ``kn``) on a lattice rotated about z, with ``[solver]
    joint_shares = shares``: periodic in x (one lattice period wide) or, with ``roller_width_d``
    > 0, that many d wide between roller faces (still periodic along z), whose ragged faces the
    periodic column does not have."""
    scene, info = jointed_scene(kn, lr=lr, rotation_deg=rotation_deg)
    scene["solver"] = {"joint_shares": shares}
    if roller_width_d > 0:
        width = roller_width_d * info["d"]
        scene["domain"]["box"][1][0] = width
        scene["boundaries"].update({"xmin": "roller", "xmax": "roller"})
        for p in scene["probes"]:
            p["point"][0] = width / 2
    return scene, info


def intact_twin(scene: dict) -> dict:
    """The same scene without its joints (the reference run of :func:`joint_filtered`)."""
    twin = {k: v for k, v in scene.items() if k != "joints"}
    twin["solver"] = {k: v for k, v in scene.get("solver", {}).items() if k != "joint_shares"}
    return twin


def joint_filtered(time: np.ndarray, v_intact: np.ndarray, kn: float, material=PAPER_ROCK) -> np.ndarray:
    """The intact model's transmitted record passed through one linear joint of ``kn``: the
    exact transmitted wave T(omega) = 2 kn / (2 kn - i omega Z) (VWS-3) applied to the pulse the
    lattice itself carried to the probe. A normally incident plane wave's transfer through the
    joint commutes with its propagation, so the lattice's own dispersion over the column's travel
    cancels and what is left against a jointed run is the joint's error alone."""
    from dlsm_plugin.analytic import vws

    dt = float(time[1] - time[0])
    ref = vws.transmitted_transient(v_intact, dt, kn, [0.0], material, t_end=float(time[-1] - time[0]) + 1e-12)
    return np.interp(time - time[0], ref.time, ref.transmitted)


def stiffness_for_Kn(Kn: float, frequency: float = F_PAPER) -> float:
    """kn (Pa/m) for a normalised stiffness Kn = kn / (omega Z)."""
    return Kn * 2.0 * np.pi * frequency * PAPER_ROCK.Z


# --------------------------------------------------------------------------- joint laws with state
def barton_bandis_scene(
    kn: float, max_closure: float, amplitude: float, n_joints: int = 1, spacing: float = 0.0, lr: float = 1 / 100
):
    """The paper's jointed column with Barton-Bandis joints (initial stiffness ``kn``) and a
    half-sine of ``amplitude`` m/s (the response depends on it); the joint probe "joint1" records
    the first joint the wave reaches."""
    scene, info = jointed_scene(kn, n_joints, spacing, lr)
    for k, j in enumerate(scene["joints"]):  # top (first reached) first
        j.update(law="barton-bandis", max_closure=max_closure, name=f"joint{k + 1}")
    scene["source"]["amplitude"] = amplitude
    scene["probes"].append({"name": "joint1", "joint": "joint1"})
    return scene, info


def barton_bandis_transmission(time, probes, lay: ColumnLayout, law, amplitude: float, length: float):
    """(T, incident peak, the reference :func:`~dlsm_plugin.analytic.nonlinear_p.p_transient`, the
    transmitted velocity, the reference's on ``time``) of a Barton-Bandis column run."""
    from dlsm_plugin.analytic.nonlinear_p import p_transient
    from dlsm_plugin.sources.pulses import HalfSine

    Cp = PAPER_ROCK.Cp
    v_inc = -probes["incident"]["velocity"][:, 1]
    v_tr = -probes["transmitted"]["velocity"][:, 1]
    T, inc_peak = _peak_ratio(time, v_inc, v_tr, lay, length, Cp)
    ys, pos = _joint_positions(lay, length)
    ref = p_transient(HalfSine(F_PAPER, amplitude), 1.0 / (1000 * F_PAPER), law, pos, PAPER_ROCK)
    t0 = pos[0] / Cp + (ys[-1] - lay.transmitted_probe) / Cp
    v_ref = np.interp(time - t0, ref.time, ref.transmitted, left=0.0, right=0.0)
    return T, inc_peak, ref, v_tr, v_ref


def coulomb_scene(
    ks: float,
    normal_stress: float,
    friction_angle_deg: float,
    amplitude: float = 1.0,
    lr: float = 1 / 100,
    tail_pulses: float = 2.0,
):
    """A normally incident S wave (half-sine at F_PAPER of ``amplitude`` m/s, polarised along x)
    across one Coulomb joint (normal y) under the initial normal stress ``normal_stress`` (Pa,
    compression: ``[initial_stress] sigma_yy = -normal_stress``); ``lr`` = d / the S wavelength.
    Probes: "incident", "transmitted" and the joint probe "joint"."""
    Cs = PAPER_ROCK.Cs
    d = lr * Cs / F_PAPER
    lay = jointed_layout(1, 0.0, d)
    dur = (lay.length - lay.transmitted_probe) / Cs + (1.0 + tail_pulses) * 0.5 / F_PAPER
    probes = {"incident": lay.incident_probe, "transmitted": lay.transmitted_probe}
    scene = column_scene(lay.length, d, {"pulse": "half-sine", "frequency": F_PAPER}, dur, probes)
    scene["source"].update(amplitude=amplitude, polarization=[1.0, 0.0, 0.0])
    scene["joints"] = [
        {
            "point": [0.0, lay.joints[0], 0.0],
            "normal": [0.0, 1.0, 0.0],
            "name": "joint",
            "law": "coulomb",
            "kn": ks,  # (a normally incident S wave does not load the joint normally)
            "ks": ks,
            "friction_angle_deg": friction_angle_deg,
        }
    ]
    scene["probes"].append({"name": "joint", "joint": "joint"})
    scene["initial_stress"] = {"sigma": [0.0, -normal_stress, 0.0, 0.0, 0.0, 0.0]}
    return scene, {"layout": lay, "d": d}


def coulomb_transmission(time, probes, lay: ColumnLayout, law, amplitude: float, length: float):
    """(T, incident peak, final slip, the reference :func:`~dlsm_plugin.analytic.coulomb_s.s_transient`,
    the transmitted velocity, the reference's on ``time``, the model's slip history) of a
    Coulomb column run. The slip is that of the joint's + side (the incident one) against its
    - side along x, the reference's w_s."""
    from dlsm_plugin.analytic.coulomb_s import s_transient
    from dlsm_plugin.sources.pulses import HalfSine

    Cs = PAPER_ROCK.Cs
    v_inc = probes["incident"]["velocity"][:, 0]
    v_tr = probes["transmitted"]["velocity"][:, 0]
    T, inc_peak = _peak_ratio(time, v_inc, v_tr, lay, length, Cs)
    slip = probes["joint"]["slip"][:, 0]
    ys, pos = _joint_positions(lay, length)
    ref = s_transient(HalfSine(F_PAPER, amplitude), 1.0 / (1000 * F_PAPER), law, pos, PAPER_ROCK)
    t0 = pos[0] / Cs + (ys[-1] - lay.transmitted_probe) / Cs
    v_ref = np.interp(time - t0, ref.time, ref.transmitted, left=0.0, right=0.0)
    return T, inc_peak, float(slip[-1]), ref, v_tr, v_ref, slip


__all__ = [
    "D_PAPER",
    "barton_bandis_scene",
    "barton_bandis_transmission",
    "coulomb_scene",
    "coulomb_transmission",
    "F_PAPER",
    "LR_PAPER",
    "ColumnLayout",
    "column_scene",
    "intact_scene",
    "intact_twin",
    "joint_filtered",
    "jointed_layout",
    "jointed_scene",
    "jointed_transmission",
    "material_table",
    "rotated_joint_scene",
    "snap",
    "stiffness_for_Kn",
]
