"""Step-response experiments on a live rig, like the thesis's Chapter 7 (Tables 7.2-7.7).

An experiment switches the rig to its (first) controller and arms it, then for every set point and repeat:
moves to the initial position, waits ``settle_time``, steps to the set point, waits ``settle_time`` and for
the rig's capture of that step (the capture whose trigger is the step's sample), measures it with
``settling_band`` and commits the run. With several controllers, each one's runs follow the previous one's,
the next controller switched in while armed (bumpless); every controller is checked against the rig first.
It runs in real time (rig time: a slowed-down rig slows the experiment down) in a background thread. The
result is every run's metrics and a table of means and population standard deviations (7.4)
per controller and set point (:func:`simulation.metrics.summarize`).

A cancel takes effect at the next motion: a run whose step was already commanded is completed first. A
rig trip (an e-stop too), a refused command or a stalled loop fails the experiment; the runs completed
so far are kept. While it runs, the experiment holds its rig (:class:`backend.rigs.commands.Exclusive`):
every other command to it (set point, trigger, controller, retune, undo, arm, disarm, faults,
disturbances, time scale; on REST and on the stream) gets a 409 naming ``experiment`` and its id;
e-stop and cancel stay allowed. When it ends (completed, failed, cancelled or interrupted) the rig's
controller and parameters from before are switched back (bumpless), then the hold ends. An experiment
arms a disarmed rig but does not start on a tripped one (a latched trip or e-stop needs an explicit arm).
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import threading
import time
from typing import Any

import numpy as np
from pydantic import Field, model_validator

from backend.records.recorder import rig_units
from backend.records.store import Store
from backend.rigs.commands import CommandError, acting_for, tripped
from backend.rigs.live import LiveRig
from backend.rigs.manager import RigManager
from backend.rigs.rig import BlockData, Capture, design_for
from simulation.analysis import closed_loop, stability
from simulation.catalog import PlantSpec, ScenarioError
from simulation.metrics import StepMetrics, step_metrics, summarize
from simulation.params import Params, quantity

log = logging.getLogger(__name__)

METRIC_FIELDS = tuple(f.name for f in dataclasses.fields(StepMetrics))
STALL_TIMEOUT = 10.0  # s of wall time without a block from the rig before an experiment gives up


class ExperimentController(Params):
    """A controller the experiment's runs use."""

    name: str = quantity(..., "", "Controller name from the catalog of the rig's plant")
    params: dict[str, Any] = Field(
        default_factory=dict, description="Controller parameters (missing: defaults)"
    )
    label: str | None = quantity(
        None,
        "",
        "Its name in the summary table, e.g. 'ZVB (K = 6000)' (default: the controller's name)",
        min_length=1,
        max_length=64,
    )


class ExperimentSpec(Params):
    """What to run: one controller or several in turn, set points x repeats each, how long to settle, how
    to judge settling."""

    controller: ExperimentController | None = quantity(None, "", "The one controller (or give controllers)")
    controllers: list[ExperimentController] | None = Field(
        None,
        min_length=1,
        max_length=10,
        description="Controllers run in turn, each for every set point and repeat (or give controller)",
    )
    setpoints: list[float] = Field(
        ...,
        min_length=1,
        max_length=50,
        json_schema_extra={"unit": "m"},
        description="Set points to step to, m, within the rig's travel",
    )
    repeats: int = quantity(3, "1", "Runs per set point", ge=1, le=100)
    settle_time: float = quantity(
        0.5, "s", "Rig time to wait at each start and at each target", gt=0.0, le=60.0
    )
    initial_position: float | None = quantity(
        None, "m", "Where every step starts (default: the rig's set point when the experiment starts)"
    )
    settling_band: float = quantity(0.02, "1", "Settling band, fraction of the step", gt=0.0, lt=1.0)

    @model_validator(mode="after")
    def _one_way(self) -> ExperimentSpec:
        if (self.controller is None) == (self.controllers is None):
            raise ValueError("give either controller or controllers")
        return self

    @property
    def groups(self) -> list[tuple[str, ExperimentController]]:
        """``(field, controller)`` in the order they run; ``field`` names it in errors
        (``controller`` or ``controllers.1``)."""
        if self.controllers is not None:
            return [(f"controllers.{i}", c) for i, c in enumerate(self.controllers)]
        assert self.controller is not None
        return [("controller", self.controller)]

    @property
    def labels(self) -> list[str]:
        """Each controller's name in the summary table, in the order they run."""
        return [c.label or c.name for _, c in self.groups]


@dataclasses.dataclass(frozen=True)
class Planned:
    """One run of an experiment: its index, its controller (index into ``groups``), set point (m), repeat."""

    index: int
    group: int
    setpoint: float
    repeat: int


class ExperimentConflictError(Exception):
    """The rig is busy with another experiment, or the experiment is not running."""


class _AbortError(Exception):
    """The service is stopping: the experiment ends 'interrupted'."""


class _FailureError(Exception):
    """The experiment cannot go on: it ends 'failed' with this message."""


def plan(spec: ExperimentSpec) -> list[Planned]:
    """Every run in order: each controller's runs together, each set point's repeats together."""
    runs = [
        (group, sp, rep)
        for group in range(len(spec.groups))
        for sp in spec.setpoints
        for rep in range(spec.repeats)
    ]
    return [Planned(i, group, sp, rep) for i, (group, sp, rep) in enumerate(runs)]


def summary_table(runs: list[Any], spec: ExperimentSpec) -> list[dict[str, Any]]:
    """Means and population standard deviations of the completed runs, one row per controller and set point
    (Tables 7.2-7.7), in the order they ran; ``controller`` is the controller's label.

    ``runs`` are :class:`backend.records.RunRow` (anything with ``index``, ``status``, ``setpoint`` and
    ``metrics``). Units: overshoot in %, settling time in s, steady-state error and RMSE in m. Settling
    entries are None if any run of that controller at that set point never settled within its record.
    """
    labels, groups_of = spec.labels, {p.index: p.group for p in plan(spec)}
    groups: dict[tuple[int, float], list[StepMetrics]] = {}
    for run in runs:
        metrics = run.metrics or {}
        if run.status != "completed" or any(
            metrics.get(k) is None for k in ("overshoot_percent", "rmse", "steady_state_error")
        ):
            continue
        values: dict[str, Any] = {k: metrics.get(k) for k in METRIC_FIELDS}
        groups.setdefault((groups_of[run.index], run.setpoint), []).append(StepMetrics(**values))
    rows = []
    for (group, setpoint), metrics_list in sorted(groups.items(), key=lambda kv: kv[0][0]):
        row = dataclasses.asdict(summarize(labels[group], metrics_list))
        rows.append({"setpoint": setpoint, "controller": row.pop("name"), **row})
    return rows


class ExperimentRunner:
    """One experiment on one rig, in its own thread."""

    def __init__(
        self,
        store: Store,
        rig: LiveRig,
        spec: ExperimentSpec,
        experiment_id: int,
        who: str,
        initial: float,
        before: dict[str, Any],
    ) -> None:
        self.store, self.rig, self.spec, self.id, self.who = store, rig, spec, experiment_id, who
        self.initial = initial
        self.before = before
        """The rig's controller before the experiment (``name``, ``params``), restored after it."""
        self.total = len(plan(spec))
        self.completed = 0
        self.current: dict[str, Any] | None = None
        self.status = "running"
        self.message: str | None = None
        self.write_times: list[float] = []
        self._cond = threading.Condition()
        self._end = rig.samples
        self._last_block = time.monotonic()
        self._captures: collections.OrderedDict[int, Capture] = collections.OrderedDict()
        self._cancel = threading.Event()
        self._abort = threading.Event()
        self._cancelled_by: str | None = None
        self._thread = threading.Thread(target=self._main, name=f"experiment-{experiment_id}", daemon=True)
        self._unsubscribe = rig.subscribe(self._on_block)

    # ---- control -----------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the experiment's thread."""
        self._thread.start()

    def cancel(self, who: str) -> None:
        """Stop at the next motion; completed runs are kept, status 'cancelled'."""
        self._cancelled_by = who
        self._cancel.set()
        with self._cond:
            self._cond.notify_all()

    def abort(self) -> None:
        """Stop now (the service is stopping): status 'interrupted'."""
        self._abort.set()
        with self._cond:
            self._cond.notify_all()

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the thread; True if it ended."""
        self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def alive(self) -> bool:
        """True while the thread runs."""
        return self._thread.is_alive()

    def progress(self) -> dict[str, Any]:
        """Fraction done, counts and the current run (index, set point, repeat, phase)."""
        current = dict(self.current) if self.current is not None else None
        return {
            "fraction": self.completed / self.total,
            "completed_runs": self.completed,
            "total_runs": self.total,
            "current": current,
            "cancelling": self._cancel.is_set(),
        }

    # ---- the rig's publishing thread: note the sample count and captures, nothing else ------------

    def _on_block(self, block: BlockData) -> None:
        with self._cond:
            self._end = block.first + block.data.shape[0]
            self._last_block = time.monotonic()
            for event in block.events:
                if event.get("type") == "capture":
                    try:
                        capture = self.rig.capture(int(event["id"]))
                    except KeyError:
                        continue
                    self._captures[capture.trigger] = capture
                    while len(self._captures) > 8:
                        self._captures.popitem(last=False)
            self._cond.notify_all()

    # ---- the experiment's thread -------------------------------------------------------------------

    def _main(self) -> None:
        with acting_for(("experiment", self.id)):
            self._run()

    def _run(self) -> None:
        status, message = "completed", None
        try:
            self._command(self.rig.arm)
            group = 0
            for run in plan(self.spec):
                if self._abort.is_set():
                    raise _AbortError
                if run.group != group and not self._cancel.is_set():  # armed, bumpless, at the set point
                    group = run.group
                    controller = self.spec.groups[group][1]
                    self._command(self.rig.set_controller, controller.name, dict(controller.params))
                if self._cancel.is_set() or not self._one_run(run):
                    status, message = "cancelled", f"cancelled by {self._cancelled_by}"
                    break
        except _AbortError:
            status, message = "interrupted", "the service stopped"
        except _FailureError as e:
            status, message = "failed", str(e)
        except Exception as e:
            log.exception("experiment %d failed", self.id)
            status, message = "failed", f"internal error: {e!r}"
        finally:
            self._unsubscribe()
            self._restore()
            self.rig.exclusive.release(("experiment", self.id))
            self.status, self.message, self.current = status, message, None
            self.rig.announce("experiment_finished", experiment=self.id, status=status, message=message)
            try:
                self.store.finish_experiment(self.id, status, message)
            except Exception:
                log.exception("experiment %d: cannot record its end (%s)", self.id, status)

    def _restore(self) -> None:
        """Switch the rig back to its controller and parameters from before (bumpless); a rig that
        refuses (its loop process is down) is logged and announced."""
        name, params = self.before["name"], self.before["params"]
        try:
            self.rig.set_controller(name, params, self.who, restore=True)
        except CommandError as e:
            log.warning("experiment %d: the rig's controller %s was not restored: %s", self.id, name, e)
            self.rig.announce("experiment_restore_failed", experiment=self.id, controller=name, reason=str(e))

    def _one_run(self, planned: Planned) -> bool:
        """One run; False if cancelled before its step (the run is then marked 'interrupted')."""
        index, setpoint = planned.index, planned.setpoint
        run = self.store.start_run(self.id, index, setpoint, planned.repeat, self.initial)
        self.current = {
            "run_id": run.id,
            "index": index,
            "controller": self.spec.labels[planned.group],
            "setpoint": setpoint,
            "repeat": planned.repeat,
            "phase": "moving to the initial position",
        }
        settle = round(self.spec.settle_time * self.rig.rate)
        try:
            moved = self._command(self.rig.set_setpoint, self.initial)
            self.current["phase"] = "settling at the initial position"
            if not self._wait_until(int(moved["sample"]) + settle, cancellable=True) or self._cancel.is_set():
                self.store.interrupt_run(run.id)
                return False
            self.current["phase"] = "stepping"
            stepped = self._command(self.rig.set_setpoint, setpoint)
            trigger = int(stepped["sample"])
            self.current["phase"] = "settling at the set point"
            self._wait_until(trigger + settle, cancellable=True)
            self.current["phase"] = "waiting for the capture"
            capture = self._wait_capture(trigger)
            self.current["phase"] = "writing"
            self._store_run(run.id, capture, index, setpoint)
            self.rig.announce("experiment_progress", experiment=self.id, **self.progress())
        except BaseException:
            self.store.interrupt_run(run.id)
            raise
        return True

    def _store_run(self, run_id: int, capture: Capture, index: int, setpoint: float) -> None:
        if capture.initial != self.initial or capture.setpoint != setpoint or self.rig.setpoint != setpoint:
            raise _FailureError(
                f"the set point was moved by someone else during run {index} "
                f"(step {capture.initial} -> {capture.setpoint} m, now {self.rig.setpoint} m)"
            )
        t = (np.arange(capture.data.shape[0]) + capture.start - capture.trigger) / capture.sample_rate
        position = capture.data[:, 0]
        try:
            metrics = step_metrics(
                t, position, setpoint, self.initial, band=self.spec.settling_band
            ).as_dict()
        except ValueError as e:
            raise _FailureError(f"cannot measure the step at sample {capture.trigger}: {e}") from None
        at_step = capture.trigger - capture.start
        measured = float(position[at_step]) if 0 <= at_step < position.size else None
        began = time.perf_counter()
        self.store.complete_run(
            run_id,
            data=capture.data,
            channels=capture.channels,
            units=rig_units(self.rig, capture.channels),
            sample_rate=capture.sample_rate,
            trigger=capture.trigger,
            start=capture.start,
            metrics=metrics,
            controller=capture.controller,
            measured_initial=measured,
            rig_capture=capture.id,
        )
        self.write_times.append(time.perf_counter() - began)
        self.completed += 1

    def _command(self, call: Any, *args: Any) -> dict[str, Any]:
        try:
            result: dict[str, Any] = call(*args, self.who)
        except CommandError as e:
            raise _FailureError(f"the rig refused a command: {e}") from None
        return result

    def _check_rig(self) -> None:
        """Called with the condition held."""
        if self._abort.is_set():
            raise _AbortError
        if not self.rig.armed:  # read before the trip: a trip sets ``trip`` first, then clears ``armed``
            trip = self.rig.trip
            raise _FailureError(f"the rig tripped: {trip.get('reason')}" if trip else "the rig was disarmed")
        if not self.rig.running or time.monotonic() - self._last_block > STALL_TIMEOUT:
            raise _FailureError("the rig's loop stopped")

    def _wait_until(self, sample: int, *, cancellable: bool) -> bool:
        """Wait until the rig has published ``sample``; False if cancelled first."""
        with self._cond:
            while self._end < sample:
                self._check_rig()
                if cancellable and self._cancel.is_set():
                    return False
                self._cond.wait(0.05)
            self._check_rig()
        return True

    def _wait_capture(self, trigger: int) -> Capture:
        """The rig's capture triggered at ``trigger`` (it is announced ``capture_post`` after the step)."""
        deadline = trigger + round(self.rig.config.capture_post * self.rig.rate) + 4 * self.rig.block_samples
        with self._cond:
            while trigger not in self._captures:
                self._check_rig()
                if self._end > deadline:
                    raise _FailureError(f"the rig announced no capture of the step at sample {trigger}")
                self._cond.wait(0.05)
            self._check_rig()  # a trip in the capture's last block
            return self._captures[trigger]


def _check_controllers(rig: LiveRig, spec: ExperimentSpec) -> None:
    """Refuse, before anything moves, a controller the rig could not run or would refuse to switch to
    while armed (its loop unstable at the rig's rate), and two controllers with one label."""
    plant = PlantSpec(model=rig.plant.name, params=rig.plant.params.model_dump(mode="json"))
    labels: dict[str, int] = {}
    for i, ((field, controller), label) in enumerate(zip(spec.groups, spec.labels, strict=True)):
        if label in labels:
            raise CommandError(
                f"{field}.label", f"controller {labels[label]} is labelled {label!r} too: give each a label"
            )
        labels[label] = i
        try:
            design = design_for(plant, controller.name, dict(controller.params), rig.rate)
        except CommandError as e:
            raise e.at(f"{field}.{e.field}") from None
        try:
            check = stability(closed_loop(rig.plant, design, rig.rate))
        except ScenarioError:  # no linear model (a relay): nothing to check
            continue
        if not check["sampled_stable"]:
            raise CommandError(
                field,
                f"{design.name} is unstable at the rig's {rig.rate:.6g} Hz (its sampled loop's largest |z| "
                f"is {check['max_pole_magnitude']:.6g}): the rig would refuse it armed",
                kind="conflict",
            )


class ExperimentManager:
    """The experiments of a service: at most one running per rig."""

    def __init__(self, store: Store, rigs: RigManager) -> None:
        self.store, self.rigs = store, rigs
        self._runners: dict[int, ExperimentRunner] = {}
        self._lock = threading.Lock()

    def start(self, rig: LiveRig, spec: ExperimentSpec, who: str) -> int:
        """Check the spec against the rig, switch the controller, start the thread; the new experiment's id.

        Raises :class:`CommandError` naming the offending field (``setpoints.1``, ``controller.params.k``),
        ``trip`` while the rig is tripped, ``experiment`` while it runs one, ``rig`` when it is not running.
        """
        lo, hi = rig.config.travel
        initial = rig.setpoint if spec.initial_position is None else spec.initial_position
        if not lo <= initial <= hi:
            raise CommandError("initial_position", f"must lie within the travel [{lo}, {hi}] m")
        for i, setpoint in enumerate(spec.setpoints):
            if not lo <= setpoint <= hi:
                raise CommandError(f"setpoints.{i}", f"must lie within the travel [{lo}, {hi}] m")
            if setpoint == initial:
                raise CommandError(
                    f"setpoints.{i}", f"equals the initial position {initial} m: there is no step"
                )
        _check_controllers(rig, spec)
        if not rig.running:
            raise CommandError("rig", f"rig {rig.id!r} is not running", kind="unavailable")
        trip = rig.trip
        if trip is not None:  # an experiment arms a disarmed rig but never clears a latched trip or e-stop
            raise tripped("an experiment", trip)
        with self._lock:
            busy = [r.id for r in self._runners.values() if r.rig is rig and r.alive]
            if busy:
                raise CommandError(
                    "experiment",
                    f"rig {rig.id!r} is running experiment {busy[0]}",
                    kind="conflict",
                    details={"experiment": busy[0]},
                )
            stored = {**spec.model_dump(mode="json"), "initial_position": initial}
            before = dict(rig.status()["controller"])
            experiment = self.store.create_experiment(rig.id, who, stored, len(plan(spec)))
            tag = f"{who} (experiment {experiment.id})"
            try:
                rig.exclusive.hold(("experiment", experiment.id))
            except CommandError:
                self.store.delete_experiment(experiment.id)
                raise
            field, first = spec.groups[0]
            try:
                with acting_for(("experiment", experiment.id)):
                    rig.set_controller(first.name, dict(first.params), tag)
            except CommandError as e:
                rig.exclusive.release(("experiment", experiment.id))
                self.store.delete_experiment(experiment.id)
                raise e.at(f"{field}.{e.field}") from None
            runner = ExperimentRunner(self.store, rig, spec, experiment.id, tag, initial, before)
            self._runners = {k: r for k, r in self._runners.items() if r.alive}
            self._runners[experiment.id] = runner
            runner.start()
        return experiment.id

    def runner(self, experiment_id: int) -> ExperimentRunner | None:
        """The live runner of an experiment, if it is still running."""
        runner = self._runners.get(experiment_id)
        return runner if runner is not None and runner.alive else None

    def cancel(self, experiment_id: int, who: str) -> ExperimentRunner:
        """Ask a running experiment to stop at its next motion."""
        runner = self.runner(experiment_id)
        if runner is None:
            raise ExperimentConflictError(f"experiment {experiment_id} is not running")
        runner.cancel(who)
        return runner

    def stop(self, timeout: float = 10.0) -> None:
        """Interrupt every running experiment (the service is stopping) and wait for them."""
        runners = list(self._runners.values())
        for runner in runners:
            runner.abort()
        for runner in runners:
            runner.join(timeout)
