"""Build a scene's model and run it: the one run loop, and the one-call Python API behind ``dlsm run``.

    scene = load_scene("examples/intact_column.toml")
    result = run_scene(scene)                  # or Simulation(scene).run()
    result.time, result.probes["far"]["velocity"]

:class:`Simulation` runs any :class:`dlsm_plugin.solver.model.Model` (the particle model, or the
coupled FEM-DLSM model a ``[fem]`` section selects, found by name in the ``dlsm_plugin.regions``
entry points): probes, field output, progress, periodic checkpoints and ``--resume`` (bit for
bit), SIGINT / SIGTERM, the run guard and summary.json are the same for every model.
"""

from __future__ import annotations

import logging
import math
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dlsm_plugin import __version__
from dlsm_plugin.errors import SceneError
from dlsm_plugin.ranks import SERIAL
from dlsm_plugin.regions.base import Region
from dlsm_plugin.regions.critical_step import summary_of as critical_step_summary
from dlsm_plugin.scene.parse import Scene
from dlsm_plugin.solver.integrator import CentralDifference
from dlsm_plugin.solver.memory import check_fits, estimate_run_memory
from dlsm_plugin.solver.model import Model, build_model
from dlsm_plugin.solver.probes import ProbeRecorder
from dlsm_plugin.solver.run_guard import CHECK_EVERY, RunFailure, RunGuard, finite_records

log = logging.getLogger(__name__)


@dataclass
class RunResult:
    time: np.ndarray
    probes: dict
    summary: dict
    region: Region = field(repr=False)
    interrupted: bool = False  # stopped early (signal or stop_after_steps); a checkpoint was written
    signum: int | None = None  # the signal that stopped it, if any
    failure: RunFailure | None = None  # the run went wrong and stopped there (no checkpoint of it)
    model: Model | None = field(default=None, repr=False)  # the run's model (coupled: .particles, .fem, ...)


def choose_step(time_control, dt_critical: float, what: str = "this model") -> tuple[float, int]:
    """The step (safety x dt_critical, or the user's dt if it is stable) and the number of steps."""
    dt_max = time_control.safety * dt_critical
    if time_control.dt is not None:
        if time_control.dt > dt_critical:
            raise SceneError(
                "time.dt",
                time_control.dt,
                f"exceeds the critical step {dt_critical:.6g} s of {what} "
                f"(allowed: 0 < dt <= {dt_critical:.6g} s; with safety {time_control.safety}: {dt_max:.6g} s)",
            )
        dt = time_control.dt
    else:
        dt = dt_max
    return dt, int(math.ceil(time_control.duration / dt - 1e-9))


class StepLoop:
    """The time loop's control: :meth:`Simulation.run`, and loops that drive a region directly.

    ``with StepLoop(...) as loop: for n in loop: <advance step n>`` hands out the steps ``first``
    (``integ.step_index``) to ``n_steps - 1``, each with its forces computed. It stops early after
    ``stop_after_steps`` steps or, with ``handle_signals``, on SIGINT / SIGTERM: then ``interrupted``
    is true (``signum``: the signal). ``show`` is ``progress`` (None: whether stderr is a terminal);
    when true, ``report(n + 1, elapsed)`` runs after a step at most every 0.5 s. :meth:`spans` hands
    out the same steps in spans, forces not computed (the fused path, :mod:`dlsm_plugin.solver.fused`).

    With ``dt_critical`` a :class:`~dlsm_plugin.solver.run_guard.RunGuard` watches the run (every
    ``CHECK_EVERY`` steps, on :meth:`sound` and after the last step): on trouble the loop stops at
    that step with ``failure`` set (a :class:`~dlsm_plugin.solver.run_guard.RunFailure`; not ``interrupted``).

    Under MPI (the region's ``ranks``) a signal reaches the ranks at different steps (``mpiexec``
    forwards SIGINT and SIGTERM to every rank): the ranks agree at the guard's check steps (every
    ``CHECK_EVERY`` steps, where they synchronise already), one ``max`` of the signal numbers each,
    and all stop before the same step, each with the same ``signum``.
    """

    def __init__(
        self,
        integ,
        n_steps: int,
        stop_after_steps: int | None = None,
        handle_signals: bool = False,
        progress: bool | None = None,
        report=None,
        dt_critical: float | None = None,
    ):
        from dlsm_plugin.solver.checkpoint import StopRequest

        self.integ, self.n_steps, self.report = integ, n_steps, report
        self.guard = None if dt_critical is None else RunGuard(integ, dt_critical, n_steps)
        self.failure: RunFailure | None = None
        self._checked = (-1, False)  # (steps, thorough) of the last check
        self.first = integ.step_index
        self.stop_at = n_steps if stop_after_steps is None else min(n_steps, self.first + int(stop_after_steps))
        self.show = sys.stderr.isatty() if progress is None else progress
        self.interrupted = False
        self.t_start = _time.perf_counter()
        self._stop = StopRequest(handle_signals)
        self.ranks = getattr(integ.region, "ranks", SERIAL)

    @property
    def signum(self) -> int | None:
        return self._stop.agreed or self._stop.signum

    def __enter__(self) -> StepLoop:
        self._stop.__enter__()
        return self

    def __exit__(self, *exc):
        return self._stop.__exit__(*exc)

    def sound(self, thorough: bool = True) -> bool:
        """Whether the state now passes the guard (true without one); records the failure if not."""
        steps = self.integ.step_index
        if self.guard is not None and self.failure is None and self._checked < (steps, thorough):
            self._checked = (steps, thorough)
            self.failure = self.guard.check(steps, thorough)
        return self.failure is None

    def __iter__(self):
        for n, _ in self.spans(lambda n, limit: n + 1):
            self.integ.compute_force()
            yield n

    def _signalled(self, n: int, sync: int) -> bool:
        """Whether a signal stops the run before step ``n``; under MPI decided at the steps
        n % sync == 0 only, over every rank (each then holds the largest signal number)."""
        if not self.ranks.distributed:
            return self._stop.signum is not None
        if n % sync:
            return False
        signum = int(self.ranks.max(int(self._stop.signum or 0)))
        if signum:
            self._stop.agree(signum)
        return signum > 0

    def spans(self, end_of, most: int = 64):
        """The steps in spans: yields (n, m) for steps n..m-1 to advance, forces not computed.

        ``end_of(n, limit)`` picks the end m (n < m <= limit); ``limit`` stops a span at the next
        guard check, the stop step, the last step and ``most`` steps. Stops, signals, the guard and
        progress act between spans (iterating the loop itself: spans of one step).
        """
        last = self.t_start
        every = self.guard.every if self.guard is not None else 0
        sync = every or (CHECK_EVERY if self.ranks.distributed else 0)  # where the ranks agree to stop
        n = self.first
        while n < self.n_steps:
            if n >= self.stop_at or self._signalled(n, sync):
                self.interrupted = self.sound()  # a failed state is a failure, not a checkpoint
                return
            limit = min(self.n_steps, self.stop_at, n + most)
            if sync:
                limit = min(limit, (n // sync + 1) * sync)
            m = end_of(n, limit)
            yield n, m
            n = m
            if every and (self.failure is not None or (n % every == 0 and not self.sound(False))):
                return
            if self.show and self.report is not None and _time.perf_counter() - last > 0.5:
                last = _time.perf_counter()
                self.report(n, last - self.t_start)
        self.sound()


class Simulation:
    """A scene's model, integrator and probes; :meth:`run` advances to ``time.duration``.

    The model is built by :func:`dlsm_plugin.solver.model.build_model` (``model``: the
    particles, or the coupled model of a ``[fem]`` scene); ``region`` is what the integrator
    advances, ``probes`` the probe operator, ``recorder`` the probe histories.

    ``stepping``: "auto" (or "fused") runs a small particle model many steps per compiled call
    where that applies (:mod:`dlsm_plugin.solver.fused`, the same floats), a stencil-path model in
    spans with its state on the grid (:mod:`dlsm_plugin.solver.grid_stepping`), "python" step by
    step; ``summary["stepping"]`` says which ran ("fused", "grid", "python"), ``summary["path"]``
    the force path (``[solver] path``: "stencil" or "csr").
    """

    def __init__(self, scene: Scene, region: Region | None = None, stepping: str = "auto"):
        from dlsm_plugin.solver.fused import STEPPING

        if stepping not in STEPPING:
            raise SceneError("stepping", stepping, f"allowed: {', '.join(STEPPING)}")
        self.stepping = stepping
        self._stepped = "python"  # what the last run used (summary.json "stepping")
        self.reduction = {"reduced": False, "factor": 1.0}
        if region is None and scene.reduce:
            from dlsm_plugin.scene.reduction import reduce_scene

            scene, self.reduction = reduce_scene(scene)
        self.scene = scene
        if region is None:
            check_fits(estimate_run_memory(scene))  # before building: refuse what cannot fit
        self.model = build_model(scene, region)
        self.region = self.model.region
        self.ranks = getattr(self.model, "ranks", SERIAL)  # MPI: each rank checkpoints its own part
        for r in _particle_regions(self.model):  # [solver] path, before the plan is built
            r.use_path(scene.solver_path)
        self.build_time = self.model.build_time
        t0 = _time.perf_counter()
        self.dt_critical = self.region.stable_dt()
        self.dt_time = _time.perf_counter() - t0
        self.dt, self.n_steps = choose_step(scene.time, self.dt_critical, self.model.what)
        axis = scene.source.axis() if scene.source is not None else 1
        self.probes = self.model.probes(scene.probes, axis)
        every = scene.time.record_every
        check_fits(estimate_run_memory(scene, self.n_steps, self.model.n_particles, built=True))  # exact step count
        self.recorder = ProbeRecorder(
            self.probes.names, self.n_steps // every + 1, getattr(self.probes, "joint_names", ())
        )
        self.integrator = CentralDifference(self.region, self.dt)
        for r in _particle_regions(self.model):  # set-up done: rows that only plans read (stencil path)
            if hasattr(r, "release_rows"):
                r.release_rows()
        self._field_state: dict | None = None  # field snapshots already on disk (set by restore)
        self._first_step = 0

    def restore(self, path: str | Path) -> None:
        """Continue from a checkpoint (``DIR/checkpoint.npz``) written by an interrupted run."""
        from dlsm_plugin.solver.checkpoint import restore

        ck = restore(self, path)
        self._field_state = {"steps": ck["field_steps"].tolist(), "times": ck["field_times"].tolist()}
        self._first_step = self.integrator.step_index

    def save_checkpoint(self, out: str | Path, fields=None) -> Path:
        """``out/checkpoint.npz`` and the probes so far (``out/probes.h5``, ``out/summary.json``)."""
        from dlsm_plugin.solver.checkpoint import CHECKPOINT_NAME, write_checkpoint

        out = Path(out)
        path = write_checkpoint(out / CHECKPOINT_NAME, self, None if fields is None else fields.state())
        result = self._result(float("nan"), interrupted=True, steps_run=0)  # (a collective call under MPI)
        if self.ranks.root:
            write_run(result, out, self.scene)
        return path

    def run(
        self,
        progress: bool | None = None,
        out: str | Path | None = None,
        stop_after_steps: int | None = None,
        handle_signals: bool = False,
    ) -> RunResult:
        """Advance to ``time.duration`` (from the restored step, after :meth:`restore`).

        Args:
            progress: progress bar on stderr (None: only when stderr is a terminal). It appears
                once a run has taken 2 s, with steps/s and the ETA.
            out: output folder for field snapshots (``[output] fields_every``), periodic
                checkpoints (``[output] checkpoint_every``) and the checkpoint of an interrupted run.
            stop_after_steps: stop after this many steps of this call, as if interrupted.
            handle_signals: SIGINT / SIGTERM stop the run after the current step (the CLI sets it).

        Every output at t = n dt has u[n] and v[n] = (v[n-1/2] + v[n+1/2]) / 2. A run that goes
        wrong (:mod:`dlsm_plugin.solver.run_guard`) stops at that step with ``result.failure``
        set and ``summary["completed"]`` false; the probes keep their finite records and no
        checkpoint is written of that state (an earlier periodic one stays).
        """
        integ, rec, probes = self.integrator, self.recorder, self.probes
        every = self.scene.time.record_every
        out = None if out is None else Path(out)
        if self.ranks.distributed:  # signals: the ranks agree on the step to stop at (StepLoop)
            progress = progress if self.ranks.root else False
        begin = getattr(self.model, "begin", None)
        if begin is not None:
            begin()
        fields = None
        if out is not None and self.scene.output.fields_every > 0:
            fields = self.model.field_writer(
                out, self.scene.output.fields, self.scene.output.fields_every, self._field_state
            )
        ckpt_every = self.scene.output.checkpoint_every if out is not None else 0
        first = integ.step_index

        def report(n_done, elapsed):
            if elapsed > 2.0:
                _progress(n_done, self.n_steps, elapsed, done=n_done - first)

        from dlsm_plugin.solver.fused import MAX_SPAN, FusedStepper
        from dlsm_plugin.solver.grid_stepping import GridStepper

        # before the clock starts: it loads its kernel
        fused = FusedStepper.of(self, self.stepping) or GridStepper.of(self, self.stepping)
        self._stepped = "python" if fused is None else getattr(fused, "stepping", "fused")
        paths: dict = {}
        loop = StepLoop(
            integ, self.n_steps, stop_after_steps, handle_signals, progress, report, dt_critical=self.dt_critical
        )

        def step(n):  # step n, its forces computed
            snap = fields is not None and fields.due(n)
            if snap:
                u_n, v_before = integ.u.copy(), integ.v.copy()
            if n % every == 0:
                taken = probes.take(integ.u, integ.v)
                integ.advance()
                rec.record(n * self.dt, *probes.sample(taken, integ.v))
            else:
                integ.advance()
            if snap:
                assert fields is not None  # snap: fields.due(n)
                fields.write(n, n * self.dt, u_n, 0.5 * (v_before + integ.v))

        def checkpoint(n):  # after step n
            if ckpt_every and (n + 1) % ckpt_every == 0 and n + 1 < self.n_steps and loop.sound():
                assert out is not None  # ckpt_every is 0 without out
                self.save_checkpoint(out, fields)

        def span_end(n, limit):  # a span stops before a field snapshot and after a checkpoint
            if fields is not None and fields.due(n):
                return n + 1
            m = n + 1
            while m < limit and not (ckpt_every and m % ckpt_every == 0) and not (fields is not None and fields.due(m)):
                m += 1
            return m

        try:
            with loop:
                if fused is None:
                    for n in loop:
                        step(n)
                        checkpoint(n)
                else:
                    for n0, n1 in loop.spans(span_end, MAX_SPAN):
                        if fields is not None and fields.due(n0):  # a snapshot: the per-step path
                            integ.compute_force()
                            step(n0)
                        else:
                            fused.advance(n0, n1)
                        checkpoint(n1 - 1)
        finally:
            if fields is not None:
                paths = fields.close()
        wall = _time.perf_counter() - loop.t_start
        steps_run = integ.step_index - first
        if loop.show and wall > 2.0:
            _progress(integ.step_index, self.n_steps, wall, end=True, done=steps_run)
        if loop.interrupted and out is not None:
            from dlsm_plugin.solver.checkpoint import CHECKPOINT_NAME, write_checkpoint

            write_checkpoint(out / CHECKPOINT_NAME, self, None if fields is None else fields.state())
        self._field_state = None if fields is None else fields.state()
        if loop.failure is not None:
            rec.count = finite_records(rec.count, rec.velocity, rec.displacement, rec.stress)
            log.info("%s", loop.failure.message())
        return self._result(wall, loop.interrupted, steps_run, loop.signum, loop.failure, paths)

    def _result(
        self,
        wall: float,
        interrupted: bool,
        steps_run: int,
        signum: int | None = None,
        failure: RunFailure | None = None,
        fields: dict | None = None,
    ) -> RunResult:
        rec, steps = self.recorder, self.n_steps
        summary: dict[str, object] = {"dlsm_plugin_version": __version__, "model": self.model.name}
        summary.update(self.model.summary(wall, steps_run, fields or {}))
        summary.update(
            {
                "dt": self.dt,
                "dt_critical": self.dt_critical,
                "n_steps": steps,
                "duration": steps * self.dt,
                "wall_time_s": wall,
                "build_time_s": self.build_time,
                "dt_estimate_time_s": self.dt_time,
                "critical_step": critical_step_summary(self.region),
                "particle_steps_per_s": self.model.n_particles * steps_run / wall if wall > 0 else float("nan"),
                "reduction": self.reduction,
                "diameter": self.scene.diameter,
                "completed": not interrupted and failure is None and self.integrator.step_index >= steps,
                "steps_done": self.integrator.step_index,
                "stepping": self._stepped,
                "path": _force_path(self.model),
            }
        )
        if self._first_step:
            summary["resumed_from_step"] = self._first_step
        if failure is not None:
            summary["failure"] = failure.as_dict()
        return RunResult(
            rec.time[: rec.count].copy(), rec.as_dict(), summary, self.region, interrupted, signum, failure, self.model
        )


def _particle_regions(model) -> list:
    """The model's particle regions that take a force path (the region, or a coupled model's particles)."""
    found = [r for r in (model.region, getattr(model.region, "particles", None)) if hasattr(r, "use_path")]
    return list({id(r): r for r in found}.values())


def _force_path(model) -> str:
    """summary.json ``path``: the force path of the model's particle bonds ("stencil", "csr"; "none")."""
    from dlsm_plugin.bonds.dlsm.paths import plan_path

    paths = {plan_path(r.plan) for r in _particle_regions(model) if r.n_particles}
    return "+".join(sorted(paths)) or "none"


def _progress(n, total, elapsed, end=False, done=None):
    """One line ``[####....] n/total steps  rate steps/s  ETA`` (rate over the ``done`` steps of this call)."""
    rate = (n if done is None else done) / elapsed if elapsed > 0 else 0.0
    eta = (total - n) / rate if rate > 0 else float("inf")
    width = 30
    fill = int(width * n / total) if total else width
    sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {n}/{total} steps  {rate:,.0f} steps/s  ETA {eta:5.1f} s")
    if end:
        sys.stderr.write("\n")
    sys.stderr.flush()


def run_scene(scene: Scene, progress: bool | None = None) -> RunResult:
    """Build and run a scene; returns time, probe histories and the summary."""
    return Simulation(scene).run(progress=progress)


def write_run(result: RunResult, out: str | Path, scene: Scene) -> None:
    """``out/probes.h5`` and ``out/summary.json`` (atomic)."""
    import json

    from dlsm_plugin.io.files import write_json, write_probes_h5

    out = Path(out)
    probes = {name: dict(fields) for name, fields in result.probes.items()}
    for p in scene.probes:
        probes[p.name]["point"] = p.point
    attrs = {
        "dlsm_plugin_version": __version__,
        "units": "SI",
        "scene": json.dumps(scene.raw, default=str) if scene.raw else "",
    }
    # the scene file itself, and how far the run got (a flushed, interrupted run says so)
    if scene.path and Path(scene.path).is_file():
        attrs["scene_toml"] = Path(scene.path).read_text()
        attrs["scene_path"] = str(Path(scene.path).resolve())
    for key in ("dt", "n_steps", "steps_done", "completed", "diameter", "n_particles"):
        if key in result.summary:
            attrs[key] = result.summary[key]
    write_probes_h5(out / "probes.h5", result.time, probes, attrs)
    write_json(out / "summary.json", result.summary)


__all__ = ["RunResult", "Simulation", "StepLoop", "choose_step", "run_scene", "write_run"]
