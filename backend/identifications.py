"""Identification jobs on live rigs: excite the armed loop, record it, estimate, fit, store.

A job holds its rig (:class:`backend.rigs.commands.Exclusive`, refusals name ``identification``),
generates the excitation at the rig's rate, has the rig's loop play it (:meth:`LiveRig.excite`: the
rig checks it against its travel, clamps and slew limits first) and waits for the loop's
``excitation_finished`` event, announcing ``identification_progress`` on the rig's stream about twice a
second. Then it fetches what the loop recorded (raw set point, plant inputs, measured position at the
loop rate), estimates the frequency responses with the controller that was in the loop, fits the modal
model and computes the margins (:func:`simulation.identify.request.analyse`, the same code as
``stagelab identify``), and stores the result with the recording (exportable as CSV and .mat).

It ends ``completed``; ``tripped`` (a trip or a disarm cut the excitation: what was measured is
estimated when at least half of it ran, and kept in any case); ``cancelled`` (the same, by a cancel);
``failed`` (the rig refused, stalled, or the estimate failed); ``interrupted`` (the service stopped:
its loops, and what they recorded, stop with it).
The hold ends with the job; the rig stays armed at its set point (an excitation moves about it).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from backend.records.store import Store, Trace
from backend.rigs.commands import CommandError, acting_for
from backend.rigs.live import LiveRig
from backend.rigs.manager import RigManager
from backend.rigs.rig import BlockData
from simulation.catalog import ControllerChoice, ScenarioError, check_rate, resolve
from simulation.identify.answer import Bode, IdentifyResult, PredictedLoop, Prediction
from simulation.identify.excitation import Signal, generate
from simulation.identify.experiment import Recording, input_direction
from simulation.identify.plant_model import measured_params
from simulation.identify.predict import predict
from simulation.identify.request import (
    IdentificationSpec,
    analyse,
    check_parameters,
    predicted_answer,
    summary,
)
from simulation.plants import PLANTS

log = logging.getLogger(__name__)

MAX_SAMPLES = 6_000_000
"""Longest excitation a live rig records (10 min at 10 kHz; about 200 MB for a two-input rig)."""
STALL_TIMEOUT = 10.0
"""s of wall time without a block from the rig before a job gives up."""
PROGRESS_INTERVAL = 0.5
"""s between ``identification_progress`` events."""


class _EndError(Exception):
    """The job ends with this status and message."""

    def __init__(self, status: str, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


class IdentificationJob:
    """One identification on one rig, in its own thread (see the module docstring)."""

    def __init__(
        self,
        store: Store,
        rig: LiveRig,
        spec: IdentificationSpec,
        signal: Signal,
        controller: dict[str, Any],
        job_id: int,
        who: str,
    ) -> None:
        self.store, self.rig, self.spec, self.signal = store, rig, spec, signal
        self.id, self.who = job_id, who
        self.controller = controller
        """The controller in the loop during the excitation (``name``, ``params``)."""
        self.phase = "starting"
        self.start: int | None = None
        """The sample the excitation started at (set when the rig accepted it)."""
        self._end = rig.samples
        self._finished: dict[int, dict[str, Any]] = {}
        """The rig's ``excitation_finished`` events by the sample their excitation started at."""
        self._last_block = time.monotonic()
        self._cond = threading.Condition()
        self._cancelled_by: str | None = None
        self._abort = threading.Event()
        self._thread = threading.Thread(target=self._main, name=f"identification-{job_id}", daemon=True)
        self.unsubscribe = rig.subscribe(self._on_block)
        """Stop following the rig's blocks (the job does when it ends; a job that never starts must)."""

    @property
    def job(self) -> tuple[str, int]:
        """The job as a rig's hold knows it."""
        return ("identification", self.id)

    @property
    def alive(self) -> bool:
        """True while the thread runs."""
        return self._thread.is_alive()

    def start_thread(self) -> None:
        """Start the job's thread."""
        self._thread.start()

    def cancel(self, who: str) -> None:
        """End the excitation now; what was measured is estimated (status 'cancelled')."""
        with self._cond:
            self._cancelled_by = who
            self._cond.notify_all()

    def abort(self) -> None:
        """The service stops: end now, status 'interrupted'."""
        self._abort.set()
        with self._cond:
            self._cond.notify_all()

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the thread; True if it ended."""
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def progress(self) -> dict[str, Any]:
        """Fraction of the excitation played, samples, and the phase."""
        total = int(self.signal.values.size)
        played = 0 if self.start is None else min(max(self._end - self.start, 0), total)
        finished = self._finished.get(self.start) if self.start is not None else None
        if finished is not None:
            played = int(finished["played"])
        return {
            "fraction": played / total,
            "played": played,
            "total": total,
            "phase": self.phase,
            "cancelling": self._cancelled_by is not None and self.alive,
        }

    # ---- the rig's publishing thread ------------------------------------------------------------------

    def _on_block(self, block: BlockData) -> None:
        with self._cond:
            self._end = block.first + block.data.shape[0]
            self._last_block = time.monotonic()
            for event in block.events:
                if event.get("type") == "excitation_finished":
                    self._finished[int(event["start"])] = event
            self._cond.notify_all()

    # ---- the job's thread -------------------------------------------------------------------------------

    def _main(self) -> None:
        status, message, result, recording = "completed", None, None, None
        try:
            with acting_for(self.job):
                outcome = self._play()
                self.phase = "estimating"
                record = self.rig.excitation_record()
            recording = self._trace(record)
            status, message = self._status(outcome, record)
            result = self._estimate(record, status)
        except _EndError as e:
            status, message = e.status, e.message
        except Exception as e:
            log.exception("identification %d failed", self.id)
            status, message = "failed", f"internal error: {e!r}"
        finally:
            self.unsubscribe()
            self.rig.exclusive.release(self.job)
            self.phase = "done"
            try:
                self.store.finish_identification(self.id, status, message, result, recording)
            except Exception:
                log.exception("identification %d: cannot record its end (%s)", self.id, status)
            self.rig.announce(
                "identification_finished", identification=self.id, status=status, message=message
            )

    def _play(self) -> dict[str, Any]:
        """Wait for the excitation's end (the loop's ``excitation_finished`` event), announcing progress."""
        self.phase = "exciting"
        stopping = False
        announced = 0.0
        while True:
            with self._cond:
                self._cond.wait(0.05)
                finished = self._finished.get(self.start) if self.start is not None else None
                cancelled = self._cancelled_by
                stalled = time.monotonic() - self._last_block > STALL_TIMEOUT
            if finished is not None:
                return finished
            if self._abort.is_set():  # the loops stop with the service: nothing to ask them for
                raise _EndError("interrupted", "the service stopped")
            if not self.rig.running or stalled:
                raise _EndError("failed", "the rig's loop stopped")
            if cancelled is not None and not stopping:
                stopping = True
                self._stop_excitation()
            if time.monotonic() - announced > PROGRESS_INTERVAL:
                announced = time.monotonic()
                self.rig.announce("identification_progress", identification=self.id, **self.progress())

    def _stop_excitation(self) -> None:
        try:
            self.rig.stop_excitation(self.who)
        except CommandError as e:  # it ended meanwhile, or the loop is down
            log.info("identification %d: stopping the excitation: %s", self.id, e)

    def _status(self, outcome: dict[str, Any], record: dict[str, Any]) -> tuple[str, str | None]:
        ended = str(record["outcome"])
        if ended == "completed":
            return "completed", None
        if ended == "stopped":
            return "cancelled", f"cancelled by {self._cancelled_by}"
        return (
            "tripped",
            f"the excitation ended early ({ended}): {record.get('reason') or outcome.get('reason')}",
        )

    def _recording(self, record: dict[str, Any]) -> Recording:
        direction = input_direction(self.rig.plant)
        control = np.asarray(record["control"], dtype=float)
        played = int(record["played"])
        return Recording(
            sample_rate=self.rig.rate,
            injection=self.spec.excitation.injection,
            excitation=self.signal.values[:played],
            setpoint=np.asarray(record["setpoint"], dtype=float),
            control=control,
            plant_input=control @ direction / float(direction @ direction),
            measured=np.asarray(record["measured"], dtype=float),
            position=np.asarray(record["measured"], dtype=float),
            tripped=record["outcome"] != "completed",
        )

    def _trace(self, record: dict[str, Any]) -> Trace:
        """The recorded samples as a stored trace: excitation, set point, measured position, inputs."""
        plant = self.rig.plant
        played = int(record["played"])
        unit = "m" if self.spec.excitation.injection == "setpoint" else plant.input_units[0]
        data = np.column_stack(
            [self.signal.values[:played], record["setpoint"], record["measured"], record["control"]]
        )
        return Trace(
            "identification",
            self.id,
            self.rig.id,
            self.rig.rate,
            int(record["start"]),
            int(record["start"]),
            ["excitation", "setpoint", "position", *(f"control_{name}" for name in plant.inputs)],
            [unit, "m", "m", *plant.input_units],
            data,
        )

    def _estimate(self, record: dict[str, Any], status: str) -> dict[str, Any] | None:
        """The identify contract's answer from what was recorded (None when under half of it ran)."""
        if int(record["played"]) < self.signal.values.size // 2:
            if status == "completed":
                raise _EndError("failed", "less than half of the excitation was recorded")
            return None
        try:  # the design model: what the controller was designed from, and the fit starts from
            plant, design = resolve(self.rig.design_model, ControllerChoice.model_validate(self.controller))
            done = analyse(self._recording(record), self.signal, plant, design, self.spec)
        except ScenarioError as e:
            raise _EndError("failed", f"the estimate failed: {e}") from None
        return summary(done).model_dump(mode="json")


class IdentificationManager:
    """The identification jobs of a service: at most one job (of any kind) holds a rig."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._jobs: dict[int, IdentificationJob] = {}
        self._lock = threading.Lock()

    def start(self, rig: LiveRig, spec: IdentificationSpec, who: str) -> int:
        """Check the spec against the rig, hold it and start the job; the new identification's id.

        The rig checks the excitation and starts it before this returns. Raises :class:`CommandError`
        naming the offending field (``excitation.f_max``; ``excitation.amplitude`` beyond the travel,
        a clamp or a slew limit; conflicts: ``armed``, ``trip``, the holder of the rig; ``rig``
        unavailable when it cannot play an excitation or its loop does not run)."""
        ex = spec.excitation
        if ex.duration * rig.rate > MAX_SAMPLES:
            raise CommandError(
                "excitation.duration",
                f"{ex.duration:.6g} s at {rig.rate:.6g} Hz exceeds the {MAX_SAMPLES} samples a live "
                "rig records",
            )
        try:
            check_parameters(spec.fit, rig.plant)
            signal = generate(ex, rig.rate)
        except ScenarioError as e:
            raise CommandError(e.field, e.detail) from None
        if not rig.running:
            raise CommandError("rig", f"rig {rig.id!r} is not running", kind="unavailable")
        controller = dict(rig.status()["controller"])
        with self._lock:
            spec_json = spec.model_dump(mode="json")
            row = self.store.create_identification(rig.id, who, spec_json, controller, signal.values.size)
            tag = f"{who} (identification {row.id})"
            job = IdentificationJob(self.store, rig, spec, signal, controller, row.id, tag)
            try:
                rig.exclusive.hold(job.job)
            except CommandError:
                job.unsubscribe()
                self.store.delete_identification(row.id)
                raise
            try:
                with acting_for(job.job):
                    job.start = int(rig.excite(signal, tag)["start"])
            except CommandError:
                job.unsubscribe()
                rig.exclusive.release(job.job)
                self.store.delete_identification(row.id)
                raise
            self._jobs = {k: j for k, j in self._jobs.items() if j.alive}
            self._jobs[row.id] = job
            job.start_thread()
        return row.id

    def job(self, identification_id: int) -> IdentificationJob | None:
        """The live job of an identification, if it still runs."""
        job = self._jobs.get(identification_id)
        return job if job is not None and job.alive else None

    def stop(self, timeout: float = 10.0) -> None:
        """Abort every running job (the service stops) and wait for them."""
        jobs = list(self._jobs.values())
        for job in jobs:
            job.abort()
        for job in jobs:
            job.join(timeout)


def prediction(
    store: Store, rigs: RigManager, identification_id: int, choice: ControllerChoice
) -> Prediction:
    """The loop ``choice`` would make with the plant identification ``identification_id`` measured,
    beside the loop it measured (CommandError naming ``identification`` or the controller's field)."""
    row = store.identification(identification_id)
    if row is None:
        raise CommandError("identification", f"there is no identification {identification_id}")
    if row.result is None or row.sample_rate is None:
        raise CommandError("identification", f"identification {identification_id} holds no estimate")
    rig = rigs.rigs.get(row.rig)
    if rig is None:
        raise CommandError("identification", f"its rig {row.rig!r} is not on this service")
    result = IdentifyResult.model_validate(row.result)
    f = np.array([np.nan if v is None else v for v in result.frequencies])
    measured = _complex(result.plant)
    try:
        plant, design = resolve(rig.design_model, choice)
        check_rate(design, row.sample_rate)
        candidate = predict(f, measured, plant, design, row.sample_rate)
    except ScenarioError as e:
        raise CommandError(e.field, e.detail) from None
    current = PredictedLoop(
        loop_gain=result.loop_gain,
        sensitivity=result.sensitivity,
        closed_loop=result.closed_loop,
        margins=result.margins,
    )
    return Prediction(
        frequencies=result.frequencies,
        coherence=result.coherence,
        controller={"name": design.name, "params": design.params.model_dump(mode="json")},
        current=current,
        candidate=predicted_answer(candidate),
    )


def identified_params(
    store: Store, rigs: RigManager, identification_id: int, rig: LiveRig
) -> dict[str, float]:
    """The plant parameters identification ``identification_id`` measured, for ``rig``'s design model
    (:func:`simulation.identify.plant_model.measured_params`: a time-domain fit's values, or the
    plant's parameters fitted to the measured plant response), SI units. CommandError naming
    ``identification`` when there is none, it holds no estimate, it is of another plant, or it gives
    no parameters."""
    row = store.identification(identification_id)
    if row is None:
        raise CommandError("identification", f"there is no identification {identification_id}")
    if row.result is None or row.sample_rate is None:
        raise CommandError("identification", f"identification {identification_id} holds no estimate")
    result = IdentifyResult.model_validate(row.result)
    model = rig.design_model
    source = rigs.rigs.get(row.rig)
    if result.parameters is not None:
        same = result.parameters.params.keys() == set(PLANTS[model.model][0].model_fields)
    else:
        same = source is not None and source.design_model.model == model.model
    if not same:
        raise CommandError(
            "identification", f"identification {identification_id} is not of a {model.model} plant"
        )
    try:
        plant, design = resolve(model, ControllerChoice.model_validate(row.controller))
        return measured_params(result, plant, design, row.sample_rate)
    except ScenarioError as e:
        raise CommandError("identification", f"identification {identification_id}: {e.detail}") from None


def _complex(bode: Bode) -> np.ndarray:
    """A response from its magnitude (dB) and phase (deg); NaN where either is None."""
    db = np.array([np.nan if v is None else v for v in bode.magnitude_db])
    deg = np.array([np.nan if v is None else v for v in bode.phase_deg])
    return np.asarray(10 ** (db / 20) * np.exp(1j * np.radians(deg)))
