"""Checkpoints: the whole state of a run in ``DIR/checkpoint.npz``, so ``dlsm run --resume`` continues
bit for bit where an interrupted run stopped (any model: particle or coupled [fem] scenes).

Contents (all numpy arrays; ``np.load`` reads them):

    u, v, f          integrator state (v is v[n-1/2]); f is recomputed on resume but kept for inspection
    t, step_index    time and index of the next step
    dt, n_steps      the step used (resume reuses it instead of re-estimating)
    rec_*            probe recorder arrays up to ``rec_count`` (time, velocity, displacement, stress, ...)
    term<k>_*        state of the region's force terms (the inclined dashpots' previous velocities)
    joint_state<k>   state of the joint bonds with a stateful law (closure, slip, ...: joints.pairs)
    field_steps, field_times   field snapshots already written (the model's field writer ``state()``)
    fingerprint      hash of the scene (its TOML table and the gmsh mesh); resume refuses another scene
    version          dlsm_plugin version that wrote it
    ranks            MPI ranks of the run: under ``mpiexec -n N`` every rank writes its own part to
                     ``checkpoint.rank<r>.npz`` (:func:`rank_path`; probes are on every rank) and
                     resumes from it on N ranks

A checkpoint is written atomically (temporary file + rename, :func:`dlsm_plugin.io.files.atomic_path`), on
SIGINT / SIGTERM (:class:`StopRequest`), by ``stop_after_steps`` and every ``[output]
checkpoint_every`` steps. The scheme is deterministic (every kernel sums each particle's bonds in a
fixed order), so the resumed run reproduces the uninterrupted one exactly.
"""

from __future__ import annotations

import hashlib
import json
import logging
import signal
import threading
from pathlib import Path

import numpy as np

from dlsm_plugin import __version__
from dlsm_plugin.errors import SceneError
from dlsm_plugin.io.files import atomic_path

log = logging.getLogger(__name__)

CHECKPOINT_NAME = "checkpoint.npz"
_REC_FIELDS = ("time", "velocity", "displacement", "stress")


def scene_fingerprint(scene) -> str:
    """sha256 of the scene table (and of the gmsh mesh nodes for gmsh scenes)."""
    h = hashlib.sha256(json.dumps(scene.raw or {}, sort_keys=True, default=str).encode())
    dom = getattr(scene, "geometry", None)
    if dom is not None:
        h.update(np.ascontiguousarray(dom.nodes).tobytes())
    return h.hexdigest()


def _recorder_arrays(rec) -> dict:
    """Time-indexed arrays of a ProbeRecorder (the four known ones and any public one added later)."""
    n_rec = rec.time.shape[0]
    names = list(_REC_FIELDS)
    for k, v in vars(rec).items():
        if (
            not k.startswith("_")
            and k not in names
            and isinstance(v, np.ndarray)
            and v.ndim >= 1
            and v.shape[0] == n_rec
        ):
            names.append(k)
    return {k: getattr(rec, k) for k in names}


def rank_path(path: str | Path, ranks=None) -> Path:
    """The checkpoint file of this rank: ``path`` itself on one rank, ``checkpoint.rank<r>.npz`` beside it
    under MPI."""
    path = Path(path)
    if ranks is None or not ranks.distributed:
        return path
    return path.with_name(f"{path.stem}.rank{ranks.rank}{path.suffix}")


def write_checkpoint(path: str | Path, sim, field_state: dict | None = None) -> Path:
    """Write ``sim``'s state to ``path`` (this rank's :func:`rank_path`) atomically; returns the path."""
    integ, rec = sim.integrator, sim.recorder
    ranks = getattr(sim, "ranks", None)
    arrays = {
        "u": integ.u,
        "v": integ.v,
        "f": integ.f,
        "t": np.float64(integ.t),
        "step_index": np.int64(integ.step_index),
        "dt": np.float64(sim.dt),
        "n_steps": np.int64(sim.n_steps),
        "rec_count": np.int64(rec.count),
        "fingerprint": np.str_(scene_fingerprint(sim.scene)),
        "version": np.str_(__version__),
        "ranks": np.int64(1 if ranks is None else ranks.size),
    }
    for k, a in _recorder_arrays(rec).items():
        arrays[f"rec_{k}"] = a[: rec.count]
    for k, term in enumerate(getattr(sim.region, "force_terms", ())):
        if hasattr(term, "state"):
            for key, val in term.state().items():
                arrays[f"term{k}_{key}"] = val
    pairs = _joint_bonds(sim.region)
    if pairs is not None:
        arrays.update(pairs.state())
    fs = field_state or {}
    arrays["field_steps"] = np.asarray(fs.get("steps", []), np.int64)
    arrays["field_times"] = np.asarray(fs.get("times", []), float)
    path = rank_path(path, ranks)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    log.info("checkpoint at step %d written to %s", integ.step_index, path)
    return path


def read_checkpoint(path: str | Path, ranks=None) -> dict:
    """The arrays of this rank's checkpoint file (:func:`rank_path`); a SceneError if there is none."""
    path = rank_path(path, ranks)
    if not path.is_file():
        raise SceneError(
            "--resume",
            str(path.parent),
            f"there is no {path.name} to resume from (the run finished, or never wrote one)",
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as exc:  # a damaged file
        raise SceneError("--resume", str(path), f"is not a readable checkpoint ({exc})") from None


def restore(sim, path: str | Path) -> dict:
    """Load a checkpoint into a freshly built :class:`~dlsm_plugin.solver.simulation.Simulation` (same scene).

    Returns the checkpoint dict (the caller hands ``field_steps``/``field_times`` to the field writer).
    """
    from dlsm_plugin.solver.integrator import CentralDifference

    ranks = getattr(sim, "ranks", None)
    ck = read_checkpoint(path, ranks)
    size = 1 if ranks is None else ranks.size
    if int(ck.get("ranks", 1)) != size:
        raise SceneError(
            "--resume", str(path), f"was written by {int(ck.get('ranks', 1))} MPI ranks; resume on as many, not {size}"
        )
    if ranks is not None and ranks.distributed and ranks.min(int(ck["step_index"])) != ranks.max(int(ck["step_index"])):
        raise SceneError(
            "--resume", str(path), "the ranks' checkpoints are of different steps (a run stopped while writing them)"
        )
    if str(ck["fingerprint"]) != scene_fingerprint(sim.scene):
        raise SceneError(
            "--resume",
            str(path),
            "was written for a different scene (or gmsh model); run without --resume (and with --force) to start again",
        )
    integ = sim.integrator
    if ck["u"].shape != integ.u.shape:
        raise SceneError("--resume", str(path), f"holds {ck['u'].size} dofs, the model has {integ.u.size}")
    dt = float(ck["dt"])
    if dt != sim.dt:
        sim.dt = dt
        sim.integrator = integ = CentralDifference(sim.region, dt)
    sim.n_steps = int(ck["n_steps"])
    integ.u[:] = ck["u"]
    integ.v[:] = ck["v"]
    integ.f[:] = ck["f"]
    integ.t = float(ck["t"])
    integ.step_index = int(ck["step_index"])
    rec = sim.recorder
    count = int(ck["rec_count"])
    if count > rec.time.shape[0]:
        raise SceneError("--resume", str(path), "holds more probe records than this scene makes")
    for k, a in _recorder_arrays(rec).items():
        key = f"rec_{k}"
        if key in ck:
            a[:count] = ck[key]
    rec.count = count
    for k, term in enumerate(getattr(sim.region, "force_terms", ())):
        if hasattr(term, "load_state"):
            prefix = f"term{k}_"
            term.load_state({key[len(prefix) :]: val for key, val in ck.items() if key.startswith(prefix)})
    pairs = _joint_bonds(sim.region)
    if pairs is not None and pairs.groups:
        try:
            pairs.load_state(ck)
        except ValueError as exc:
            raise SceneError("--resume", str(path), f"does not hold this model's joint state ({exc})") from None
    log.info("resumed at step %d of %d (t = %g s)", integ.step_index, sim.n_steps, integ.t)
    return ck


def _joint_bonds(region):
    """The joint pair bonds of a particle region (or of a coupled region's particle part), or None."""
    for r in (region, getattr(region, "particles", None)):
        pairs = getattr(r, "pairs", None)
        if pairs is not None and hasattr(pairs, "state"):
            return pairs
    return None


class StopRequest:
    """Context manager: SIGINT / SIGTERM ask the run to stop after the current step.

    ``signum`` is the signal received (None while running). A second signal restores the default
    handlers and raises KeyboardInterrupt (to get out of a stuck write). Inactive off the main
    thread or when ``enabled`` is false.
    """

    SIGNALS = tuple(s for s in (getattr(signal, "SIGINT", None), getattr(signal, "SIGTERM", None)) if s is not None)

    def __init__(self, enabled: bool = True):
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.signum: int | None = None
        self.agreed: int | None = None  # MPI: the signal the ranks stop on (see :meth:`agree`)
        self._old: dict = {}

    def agree(self, signum: int) -> None:
        """Under MPI the ranks stop on ``signum``, received here or on another rank: a rank that
        has not received it yet will (``mpiexec`` forwards it to every rank), after its handler
        is gone perhaps, so on exit it swallows that one signal (then the default handler is back)."""
        self.agreed = signum

    def _handler(self, signum, frame):
        if self.signum is not None:
            self._restore()
            raise KeyboardInterrupt
        self.signum = signum
        log.warning("received signal %d: stopping after this step and writing a checkpoint", signum)

    def _restore(self):
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}

    def __enter__(self):
        if self.enabled:
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        self._restore()
        late = self.agreed if self.enabled and self.signum is None else None
        if late is not None:
            old = signal.getsignal(late)

            def once(signum, frame):
                signal.signal(late, old)

            signal.signal(late, once)
        return False

    @property
    def exit_code(self) -> int:
        """128 + signal number (130 for SIGINT, 143 for SIGTERM), the shell convention."""
        return 128 + int(self.signum) if self.signum is not None else 0


__all__ = [
    "CHECKPOINT_NAME",
    "StopRequest",
    "rank_path",
    "read_checkpoint",
    "restore",
    "scene_fingerprint",
    "write_checkpoint",
]
