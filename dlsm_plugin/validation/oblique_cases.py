"""Oblique incidence on one joint: the slab model and its comparison with Schoenberg's reference.

The source is a plane P wave along -y entering through ymax (sources are normal to a box face), so
the *joint* is tilted: its normal n = (sin theta, cos theta, 0) makes the angle theta with the wave
direction. The lattice stays aligned with the box, so at 30 and 60 deg the joint is inclined to
the lattice planes. The slab is one lattice period thick along the joint's strike z (periodic: the
joint plane is invariant along z) and wide across (x, y), the joint trace crossing it from the xmin
side (its upper end, where the incident wave meets it first) down to the xmax side or the bottom.

Sides (docs/validation.md, "Oblique incidence on one joint"): xmin and xmax are rollers. They are exact for
the incident and the transmitted P (plane waves along y with u_x = 0 and sigma_xy = 0 on x = const),
so only the converted waves (reflected P and SV, transmitted SV) and the joint's ends disturb the
infinite-joint solution there. ymin is viscous; ymax is the source (absorbing too).

Frame of the reference (:mod:`dlsm_plugin.analytic.oblique`): X along -n (into the transmitted
side), Y = (cos theta, -sin theta, 0) along the joint, so that the incident slowness is
(q_P, p) as there. The transmitted P is polarised along the propagation, -y in the box; the
transmitted SV along d_S = (-sin theta_s, cos theta_s) in (X, Y), which is
(cos(theta - theta_s), -sin(theta - theta_s), 0) in the box. A probe velocity v therefore splits
exactly into the two plane waves, v = a_P d_P + a_S d_S (OBV-1):

    a_S = v_x / cos(theta - theta_s),     a_P = -v_y - v_x tan(theta - theta_s).

At a point r a distance X behind the joint (foot O on the joint) the transmitted waves arrive
q_P X and q_S X after the incident reached O (the plane-wave phase s.r with slowness (q, p)),
so the reference there is T_P(t - t_O - q_P X) and T_S(t - t_O - q_S X), t_O = (ymax - y_O)/Cp.
The joint trace crosses the lattice planes at an irrational slope (tan 30, tan 60 deg), so its cut
bonds make a quasi-periodic pattern along it and single particles behind it differ by a few
tenths of a percent of the S peak; each distance is therefore read on a line of probes parallel
to the joint, whose waveforms are averaged on the delay-aligned time tau = t - t_O - q X.

Time windows (OBV-2): the slab's answer at a probe equals the infinite joint's until a wave that
met a side, the bottom, the source face or a joint end arrives. Everything scattered starts on the
joint at a point j when the incident reaches it, t_j = (ymax - y_j)/Cp, and travels at most at Cp
(the lattice's waves are not faster), so a wave that met the face with image r' of the probe
(mirrored in it) cannot arrive before min_j t_j + |j - r'|/Cp; a joint end lies on a face, so this
bound includes its diffraction. The layout is sized so that the bound comes after the end of each
probe's read window (the wave's arrival plus ``window``), and :func:`edge_arrival` gives it.

Reference (OBV-3): Schoenberg's waves for the incident pulse the lattice really brings to the
joint, recorded at a probe just before it (:func:`oblique_transmission`), so that the lattice's
dispersion over the path from the source (up to 870 d at 60 deg) is not counted as the joint's
error; the peak-ratio form of the column studies is reported beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.errors import require_range
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.validation.cases import F_PAPER, material_table

#: the faces the side bound (OBV-2) mirrors a probe in, in the order :func:`edge_arrival` returns
FACES = ("xmin", "xmax", "ymax", "ymin")

#: duration of the 20 kHz half-sine (s)
PULSE = 0.5 / F_PAPER


@dataclass(frozen=True)
class ObliqueProbe:
    """A probe of the slab: ``side`` "incident" (before the joint) or "transmitted"; ``line`` the
    transmitted line it belongs to (its target distance in d; -1 for the incident probe);
    ``distance`` its real distance to the joint plane (m); ``foot_time`` when the incident reaches
    its foot on the joint (s); ``read_end`` the end of its read window (s)."""

    name: str
    side: str
    line: int
    point: tuple[float, float, float]
    distance: float
    foot_time: float
    read_end: float


@dataclass(frozen=True)
class ObliqueSlab:
    """The slab model: box ``width`` x ``height`` x d (m), the joint through ``joint_point`` with
    normal (sin theta, cos theta, 0), its probes, the transmitted probes' read ``window`` and the
    run's ``duration`` (s)."""

    theta_deg: float
    d: float
    width: float
    height: float
    joint_point: tuple[float, float, float]
    probes: tuple[ObliqueProbe, ...]
    window: float
    duration: float

    @property
    def normal(self) -> np.ndarray:
        th = math.radians(self.theta_deg)
        return np.array([math.sin(th), math.cos(th), 0.0])

    @property
    def n_particles(self) -> int:
        """Particles of the slab (one lattice plane along z)."""
        return (round(self.width / self.d) + 1) * (round(self.height / self.d) + 1)


def slownesses(theta_deg: float, material: Material = PAPER_ROCK) -> tuple[float, float, float, float]:
    """(p, q_P, q_S, theta_s) of an incident P at theta (OB-1): slowness along the joint, the P and S
    slownesses across it (s/m), and the transmitted SV's angle from the normal (rad)."""
    th = math.radians(theta_deg)
    p = math.sin(th) / material.Cp
    qS = math.sqrt(1.0 / material.Cs**2 - p * p)
    return p, math.cos(th) / material.Cp, qS, math.asin(p * material.Cs)


def edge_arrival(slab: ObliqueSlab, points, material: Material = PAPER_ROCK) -> np.ndarray:
    """(m, 4): the earliest time (s) a wave that met each face (``FACES`` order) can reach each of
    the ``points`` (m, 2 or 3) (OBV-2): scattered by the joint at a point j of its trace inside the
    box when the incident reaches it, then mirrored in the face, at the speed Cp."""
    r = np.atleast_2d(np.asarray(points, float))[:, :2]
    W, H, d = slab.width, slab.height, slab.d
    x = np.linspace(0.0, W, int(math.ceil(2.0 * W / d)) + 1)  # the trace sampled every d/2
    y = slab.joint_point[1] - (x - slab.joint_point[0]) * math.tan(math.radians(slab.theta_deg))
    x, y = x[y >= 0.0], y[y >= 0.0]  # below y = 0 the trace has left through the bottom
    tj = (H - y) / material.Cp
    images = (
        (-r[:, 0], r[:, 1]),
        (2.0 * W - r[:, 0], r[:, 1]),
        (r[:, 0], 2.0 * H - r[:, 1]),
        (r[:, 0], -r[:, 1]),
    )
    return np.stack(
        [np.min(tj + np.hypot(x - ix[:, None], y - iy[:, None]) / material.Cp, axis=1) for ix, iy in images], axis=1
    )


def side_slack(slab: ObliqueSlab, material: Material = PAPER_ROCK) -> np.ndarray:
    """Per face (``FACES``), min over the probes of the side bound (OBV-2) minus the probe's read
    end (s): all >= 0 when no side effect reaches a probe within its window."""
    pts = np.array([p.point for p in slab.probes])
    ends = np.array([p.read_end for p in slab.probes])
    return np.min(edge_arrival(slab, pts, material) - ends[:, None], axis=0)


def read_end(theta_deg: float, side: str, X: float, window: float, material: Material) -> float:
    """The end of a probe's read window after the incident reaches its foot (s): an incident probe
    reads until the reflected P arrives (q_P X later), a transmitted one until its last wave (SV,
    q_S X; P at normal incidence) has arrived and ``window`` passed."""
    _, qP, qS, _ = slownesses(theta_deg, material)
    if side == "incident":
        return qP * X
    return (qS if theta_deg > 0 else qP) * X + window


def _cells(length: float, d: float) -> int:
    """Whole cells of side d covering ``length`` (a length that is a whole number of cells up to
    round-off counts as that number: the layout must not depend on how d was computed)."""
    return int(math.ceil(length / d - 1e-9))


def _place(theta_deg, d, sizes, targets, window, material) -> ObliqueSlab:
    """The slab for the sizes (left, right, top, bottom) (m) around the origin O of the probe
    targets: the joint through the cell centre nearest O, each probe on the particle nearest its
    target (side, line, X, Y) (X before/behind the joint, Y along it), the box sides whole
    multiples of d, the bottom ``bottom`` below the lowest probe, the top ``top`` above the joint's
    upper end."""
    left, right, top, bottom = sizes
    th = math.radians(theta_deg)
    n = np.array([math.sin(th), math.cos(th), 0.0])
    t = np.array([math.cos(th), -math.sin(th), 0.0])
    rel = np.array([(X if side == "incident" else -X) * n + Y * t for side, _, X, Y in targets])
    i0 = _cells(left - min(0.0, rel[:, 0].min()), d)
    j0 = _cells(bottom - rel[:, 1].min(), d)
    joint = np.array([(i0 + 0.5) * d, (j0 + 0.5) * d, 0.5 * d])
    width = (i0 + _cells(right + max(0.0, rel[:, 0].max()), d)) * d
    height = _cells(joint[1] + joint[0] * math.tan(th) + top, d) * d
    probes = []
    for (side, line, _, Y), r in zip(targets, rel):
        p = np.round((joint + r) / d - 1e-6) * d  # a target halfway between particles: the lower one
        p[2] = 0.0
        s = float((p - joint) @ n)  # > 0 before the joint
        t_O = (height - (p - s * n)[1]) / material.Cp
        name = "incident" if side == "incident" else f"t{line}_{round(Y / d):+d}"
        end = t_O + read_end(theta_deg, side, abs(s), window, material)
        probes.append(ObliqueProbe(name, side, line, (float(p[0]), float(p[1]), 0.0), abs(s), t_O, end))
    duration = max(pr.read_end for pr in probes) + 2.0 * d / material.Cp
    jp = (float(joint[0]), float(joint[1]), float(joint[2]))
    return ObliqueSlab(theta_deg, d, width, height, jp, tuple(probes), window, duration)


def oblique_slab(
    theta_deg: float,
    d: float,
    distances_d=(10, 20),
    half_span_d: int = 20,
    window: float = 2.0 * PULSE,
    top_margin_d: int = 10,
    material: Material = PAPER_ROCK,
) -> ObliqueSlab:
    """The smallest slab whose probes read their windows before any side effect arrives (OBV-2).

    Args:
        theta_deg: angle of incidence = the joint normal's angle from y, 0 <= theta < 90.
        d: lattice spacing (m).
        distances_d: the transmitted probe lines' distances behind the joint, in d.
        half_span_d: each line has the particles nearest the points Y = -half_span_d ... half_span_d
            (in d) along the joint from the line's centre, d apart.
        window: each transmitted probe reads its waves' arrival plus ``window`` (s); default two
            durations of the 20 kHz half-sine (its peak and the joint's relaxation tail).
        top_margin_d: the joint's upper end stays at least this many d below the source face.

    The incident probe sits before the joint, far enough that the whole incident half-sine passes
    it before the reflected P arrives (2 q_P X_i = 1.2 pulse durations).
    """
    theta_deg = require_range("oblique.theta_deg", theta_deg, 0.0, 90.0, lo_open=False)
    d = require_range("oblique.d", d, 0.0, None)
    _, qP, _, _ = slownesses(theta_deg, material)
    targets = [("incident", -1, 0.6 * PULSE / qP, 0.0)]
    targets += [("transmitted", k, k * d, y * d) for k in distances_d for y in range(-half_span_d, half_span_d + 1)]
    cells = [0, 0, top_margin_d, 0]  # the sizes (left, right, top, bottom) in d
    tie = 1e-3 * d / material.Cp  # a bound equal to the read end up to round-off does not clear it

    def ok(trial: list[int], k: int) -> bool:
        slab = _place(theta_deg, d, [c * d for c in trial], targets, window, material)
        return bool(side_slack(slab, material)[k] > tie)

    for _ in range(2):  # each size moves mainly its own face's slack: two sweeps settle them
        for k in range(4):
            lo, hi = cells[k], max(cells[k], 1)
            while not ok(cells[:k] + [hi] + cells[k + 1 :], k):
                lo, hi = hi, 2 * hi
            while hi - lo > 1:  # the least whole number of cells that clears face k
                mid = (lo + hi) // 2
                lo, hi = (lo, mid) if ok(cells[:k] + [mid] + cells[k + 1 :], k) else (mid, hi)
            cells[k] = hi if not ok(cells[:k] + [lo] + cells[k + 1 :], k) else lo
    slab = _place(theta_deg, d, [c * d for c in cells], targets, window, material)
    while (bad := np.flatnonzero(side_slack(slab, material) <= tie)).size:  # what the sizes share
        for k in bad.tolist():
            cells[k] += 1
        slab = _place(theta_deg, d, [c * d for c in cells], targets, window, material)
    return slab


def oblique_scene(slab: ObliqueSlab, kn: float, ks: float, material: Material = PAPER_ROCK) -> dict:
    """The scene of a slab: roller sides, periodic along the strike z, viscous bottom, the 20 kHz
    half-sine P wave from ymax, one linear joint (kn, ks in Pa/m), nearest-particle probes."""
    return {
        "material": material_table(material),
        "lattice": {"kind": "cubic", "diameter": slab.d},
        "domain": {"box": [[0.0, 0.0, 0.0], [slab.width, slab.height, slab.d]]},
        "source": {
            "face": "ymax",
            "quantity": "velocity",
            "amplitude": 1.0,
            "pulse": "half-sine",
            "frequency": F_PAPER,
        },
        "boundaries": {
            "ymin": "viscous",
            "xmin": "roller",
            "xmax": "roller",
            "zmin": "periodic",
            "zmax": "periodic",
        },
        "joints": [{"point": list(slab.joint_point), "normal": [float(c) for c in slab.normal], "kn": kn, "ks": ks}],
        "probes": [{"name": p.name, "point": list(p.point)} for p in slab.probes],
        "time": {"duration": slab.duration, "safety": 0.8},
    }


def split_velocity(v: np.ndarray, theta_deg: float, material: Material = PAPER_ROCK) -> tuple[np.ndarray, np.ndarray]:
    """(a_P, a_S): velocities (nt, 3) behind the joint split into the transmitted P (along -y) and
    SV (along (cos(theta - theta_s), -sin(theta - theta_s), 0)) plane waves (OBV-1)."""
    _, _, _, ths = slownesses(theta_deg, material)
    g = math.radians(theta_deg) - ths
    return -v[:, 1] - v[:, 0] * math.tan(g), v[:, 0] / math.cos(g)


#: the comparison's time step is the run's over SUB: cubic splines carry the records onto it
SUB = 4


def _signed_peak(a: np.ndarray) -> float:
    """The value of largest magnitude, refined by a parabola through the three samples around it
    (the sampled maximum of a peak of width T misses it by up to (pi dt / T)^2 / 2)."""
    if a.size == 0:
        return 0.0
    k = int(np.argmax(np.abs(a)))
    if 0 < k < a.size - 1:
        lo, mid, hi = a[k - 1], a[k], a[k + 1]
        den = lo - 2.0 * mid + hi
        if den != 0.0:
            return float(mid - 0.125 * (hi - lo) ** 2 / den)
    return float(a[k])


def _lag(a: np.ndarray, ref: np.ndarray, dt: float) -> float:
    """How late ``a`` is against ``ref`` (s): the cross-correlation's peak, refined by a parabola
    through its three highest samples."""
    c = np.correlate(a, ref, mode="full")
    k = int(np.argmax(c))
    frac = 0.0
    if 0 < k < c.size - 1:
        den = c[k - 1] - 2.0 * c[k] + c[k + 1]
        frac = 0.5 * (c[k - 1] - c[k + 1]) / den if den != 0.0 else 0.0
    return (k - (ref.size - 1) + frac) * dt


def oblique_transmission(
    time: np.ndarray, probes: dict, slab: ObliqueSlab, kn: float, ks: float, material: Material = PAPER_ROCK
) -> dict:
    """DLSM against Schoenberg's reference on each transmitted line of a slab run (OBV-3).

    ``probes`` has the run's probe histories. The incident probe's velocity along -y, from the
    wave's arrival there to its read end (before the reflections come), is the *lattice's own
    incident*: the reference driven by it (``oblique_transient`` with those samples) gives the
    waves the joint should transmit of the pulse the lattice really brings, after its dispersion
    over the path from the source (Fig 5's business, not the joint's). On each line the probes'
    a_P and a_S (OBV-1) are averaged on the delay-aligned times tau_P = t - t_O - q_P X and tau_S
    (each probe its own foot time and distance) up to the end of the line's window. Records are
    carried onto these times by cubic splines at a step dt / SUB, on which the references are
    computed, so that neither side loses peak to interpolation or sampling.

    Returns the reference's peaks and angles, the incident peak, and per line: the signed peaks of
    the averages against those of the own-incident reference (``P_error``, ``S_error``: the
    criterion) and, as the column studies count, as peak ratios over the incident peak against the
    exact pulse's reference (``P_ratio``, ``P_ratio_error``, ...); at normal incidence, with no
    converted S, ``S_error`` is the S peak over the incident's. Also the spread of the single
    probes' peaks, the waveforms' relative L2 in the window and how late they are (the
    cross-correlation's peak), and the series.
    """
    from scipy.interpolate import CubicSpline

    from dlsm_plugin.analytic.oblique import oblique_transient
    from dlsm_plugin.sources.pulses import HalfSine

    th = slab.theta_deg
    _, qP, qS, _ = slownesses(th, material)
    h = float(time[1] - time[0]) / SUB

    def reference(pulse):
        return oblique_transient(pulse, h, kn, ks, material, wave="p", incidence_deg=th, t_end=float(time[-1]))

    inc = next(p for p in slab.probes if p.side == "incident")
    t_arr = (slab.height - inc.point[1]) / material.Cp
    own = CubicSpline(time, -probes[inc.name]["velocity"][:, 1])(t_arr + h * np.arange(int((inc.read_end - t_arr) / h)))
    inc_peak = abs(_signed_peak(own))
    exact, ref = reference(HalfSine(F_PAPER)), reference(own)
    ex_in = abs(_signed_peak(exact.incident))
    ex_P, ex_S = _signed_peak(exact.transmitted_p) / ex_in, _signed_peak(exact.transmitted_s) / ex_in
    lines = []
    for line in sorted({p.line for p in slab.probes if p.side == "transmitted"}):
        members = [p for p in slab.probes if p.line == line]
        start = -int(round(0.2 * PULSE / h))
        tau_P, tau_S = (
            np.arange(start, int(min(p.read_end - p.foot_time - q * p.distance for p in members) / h) + 1) * h
            for q in (qP, qS)
        )
        singles, aP_sum, aS_sum = [], np.zeros(tau_P.size), np.zeros(tau_S.size)
        for p in members:
            a_P, a_S = split_velocity(probes[p.name]["velocity"], th, material)
            P_i = CubicSpline(time, a_P)(tau_P + p.foot_time + qP * p.distance)
            S_i = CubicSpline(time, a_S)(tau_S + p.foot_time + qS * p.distance)
            aP_sum += P_i
            aS_sum += S_i
            singles.append((_signed_peak(P_i), _signed_peak(S_i)))
        a_P, a_S = aP_sum / len(members), aS_sum / len(members)
        r_P = np.interp(tau_P, ref.time, ref.transmitted_p, left=0.0, right=0.0)  # on ref's grid: exact samples
        r_S = np.interp(tau_S, ref.time, ref.transmitted_s, left=0.0, right=0.0)
        P, S, rP, rS = (_signed_peak(a) for a in (a_P, a_S, r_P, r_S))
        sP, sS = np.array(singles).T
        lines.append(
            {
                "line_d": line,
                "distance_m": float(np.mean([p.distance for p in members])),
                "n_probes": len(members),
                "P_dlsm": P,
                "P_ref": rP,
                "P_error": P / rP - 1.0,
                "S_dlsm": S,
                "S_ref": rS,
                # no converted S at normal incidence: its peak over the incident's
                "S_error": S / rS - 1.0 if th > 0 else S / inc_peak,
                "P_ratio": P / inc_peak,
                "P_ratio_ref": ex_P,
                "P_ratio_error": P / inc_peak / ex_P - 1.0,
                "S_ratio": S / inc_peak,
                "S_ratio_ref": ex_S,
                "S_ratio_error": S / inc_peak / ex_S - 1.0 if th > 0 else S / inc_peak,
                "P_single_spread": float(np.std(sP / rP)),
                "S_single_spread": float(np.std(sS / rS)) if th > 0 else float(np.std(sS) / inc_peak),
                "P_l2": float(np.linalg.norm(a_P - r_P) / np.linalg.norm(r_P)),
                "S_l2": float(np.linalg.norm(a_S - r_S) / np.linalg.norm(r_S)) if th > 0 else math.nan,
                "P_lag_s": _lag(a_P, r_P, h),
                "S_lag_s": _lag(a_S, r_S, h) if th > 0 else math.nan,
                "series": {
                    k: v[::SUB]
                    for k, v in {
                        "tau_P": tau_P,
                        "tau_S": tau_S,
                        "a_P": a_P,
                        "a_S": a_S,
                        "ref_P": r_P,
                        "ref_S": r_S,
                    }.items()
                },
            }
        )
    return {"incident_peak": inc_peak, "ref_peaks": exact.peaks, "angles": exact.angles, "lines": lines}


__all__ = [
    "FACES",
    "PULSE",
    "SUB",
    "ObliqueProbe",
    "ObliqueSlab",
    "edge_arrival",
    "oblique_scene",
    "oblique_slab",
    "oblique_transmission",
    "read_end",
    "side_slack",
    "slownesses",
    "split_velocity",
]
