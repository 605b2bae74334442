"""A live rig whose loop runs in a process of its own.

In the service's process a loop thread shares the interpreter lock with the event loop, the request
handlers and the records writer: a block that falls due while one of them holds it waits. Measured with
the piezo rig during 20 s of simulation and linearisation requests (``python -m benchmarks.streaming``,
``requests_*`` rows, four runs): block lateness p99 1.0-2.8 ms as a thread, 0.05-0.09 ms in its own
process (the largest lateness, 20-124 ms and 0.6-32 ms, is the machine's). :class:`RigProcess` runs the
rig (:func:`backend.rigs.build.build_rig`) in a child process, where its loop thread is the only thread
with steady work, and gives the service the rig's interface (:class:`backend.rigs.live.LiveRig`); the
service's event loop reads the child's messages.

One socket pair (:mod:`backend.rigs.wire`) joins them:

- service -> rig: requests ``(id, method, args, kwargs, deadline)``, answered in order by the child's
  main thread; a request read after its deadline (``time.monotonic`` s, None: never) is answered
  cancelled without being carried out, and so is one the loop thread did not take by then;
- rig -> service, in order: ``("hello", description)`` once the rig is built; ``("block", first, rows,
  samples as float64 bytes, events, armed, tripped, captures, state)`` for every block the loop runs,
  with the captures its events announce and the state the service reads when it changed (else None);
  ``("reply", id, value, error, samples, state, status)``; ``("status", status)`` from the main thread
  every :data:`STATUS_INTERVAL` s without requests.

The service answers status reads from its copy (no round trip into the loop per read), with the set
point, flags and sample count of the latest block or reply. A reply's state is read after its command
took effect and every later block's is newer, so a caller sees its own command at once.

The service watches the blocks: none for ``watchdog_blocks`` block periods trips the rig (cause
``loop_stalled``), latched on the service's side (motion commands refused, ``armed`` false) and in the
loop process (a latch request that waits for it there) until an explicit arm once the loop answers
again. A loop process that dies is restarted with its rig tripped (cause ``process_exit``) until an
explicit arm; the restart is an audited command (``restart``, by ``service``). The child stops its rig
(safe outputs) when asked, on SIGTERM, and when the service's end of the socket closes: no loop
outlives its service.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import gc
import itertools
import logging
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from backend.rigs import wire
from backend.rigs.build import build_rig
from backend.rigs.commands import (
    COMMAND_TIMEOUT,
    NO_DEADLINE,
    CommandError,
    Exclusive,
    Ticket,
    not_taken,
    ticketed,
    tripped,
)
from backend.rigs.config import LiveRigConfig
from backend.rigs.pacing import SWITCH_INTERVAL
from backend.rigs.rig import CAPTURES_KEPT, BlockData, Capture, Rig, Subscribers
from backend.rigs.triggers import TriggerConfig
from simulation.catalog import PlantSpec
from simulation.identify.excitation import Signal
from simulation.plants import PLANTS, build_plant
from simulation.plants.base import PlantModel

START_TIMEOUT = 120.0
"""s a loop process may take to import and build its rig."""
REPLY_GRACE = 1.0
"""s the service waits for a reply past its command's deadline before it answers pending."""
ESTOP_WAIT = 1.0
"""s the service waits for an e-stop's reply before it answers pending (and latches the trip itself)."""
STATUS_INTERVAL = 0.1
"""s between the status copies a loop process sends while no request comes."""
RESTARTS = 3
"""Restarts of a rig's loop process within :data:`RESTART_WINDOW`; one more death leaves it down."""
RESTART_WINDOW = 60.0
"""s, see :data:`RESTARTS`."""
REQUESTS = frozenset(
    {
        "set_setpoint",
        "trigger",
        "set_trigger",
        "set_controller",
        "patch_params",
        "set_design_model",
        "undo_params",
        "redo_params",
        "arm",
        "disarm",
        "estop",
        "inject_fault",
        "set_disturbance",
        "set_time_scale",
        "reset_stats",
        "excite",
        "stop_excitation",
        "excitation_record",
        "latch",
        "announce",
    }
)
"""The rig methods the service may call in the loop process."""
WHILE_TRIPPED = frozenset(
    {"arm", "disarm", "estop", "latch", "reset_stats", "stop_excitation", "excitation_record", "set_trigger"}
)
"""Commands that pass the service's own latch (``loop_stalled``, ``process_exit``)."""
WHILE_STALLED = frozenset({"estop", "latch", "reset_stats"})
"""Commands sent to a loop that does not answer (they wait there for it)."""

log = logging.getLogger(__name__)


def _running_loop() -> asyncio.AbstractEventLoop | None:
    try:
        return asyncio.get_running_loop()
    except RuntimeError:
        return None


class RigStartError(RuntimeError):
    """A loop process that did not build its rig (the message says why)."""


class _Waiting:
    """A request the service waits for: its method and, once it came, the reply."""

    def __init__(self, method: str) -> None:
        self.method = method
        self.done = threading.Event()
        self.value: Any = None
        self.error: CommandError | None = None


class RigProcess:
    """The service's side of a rig running in its own process (see the module docstring)."""

    def __init__(self, config: LiveRigConfig, watchdog_blocks: int = 0) -> None:
        self.config = config
        self.watchdog_blocks = watchdog_blocks
        """Block periods without a block after which the rig trips (0: no watchdog)."""
        self.ready = threading.Event()
        self.captures: collections.deque[Capture] = collections.deque(maxlen=CAPTURES_KEPT)
        self.setpoint = config.initial_position
        self.samples = 0
        self.previous_params: dict[str, Any] | None = None
        self.pid: int | None = None
        """The loop process's id (None until it started)."""
        self.restarts = 0
        """Times the loop process was restarted."""
        self.exclusive = Exclusive(config.id)
        self._child_armed = False
        self._child_trip: dict[str, Any] | None = None
        self._latched: dict[str, Any] | None = None  # the service's own trip, until an arm succeeds
        self._stalled = False
        self._last_block = time.monotonic()
        self._time_scale = 1.0
        self._hello: dict[str, Any] | None = None
        self._plant: tuple[str, dict[str, Any], PlantModel] | None = None
        self._model: PlantSpec | None = None
        self._trigger: TriggerConfig | None = None
        self._status: dict[str, Any] = {}
        self._process: subprocess.Popen[bytes] | None = None
        self._sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._parser = wire.Parser()
        self._subscribers = Subscribers(config.id)
        self._replies: dict[int, _Waiting] = {}
        self._abandoned: dict[int, str] = {}  # answered pending: their outcome is published when it comes
        self._ids = itertools.count(1)
        self._start: tuple[float, float, int] = (0.0, 0.0, 0)
        self._restart_times: collections.deque[float] = collections.deque(maxlen=RESTARTS)
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._ended = threading.Event()
        self._stopping = False

    # ---- description (known once the process has built the rig) ------------------------------------

    @property
    def id(self) -> str:
        """The rig id of the configuration."""
        return self.config.id

    def _described(self, key: str) -> Any:
        if self._hello is None:
            raise RuntimeError(f"rig {self.id}: its loop process has not started")
        return self._hello[key]

    @property
    def rate(self) -> float:
        """Sample rate, Hz."""
        return float(self._described("rate"))

    @property
    def block_samples(self) -> int:
        """Samples per block."""
        return int(self._described("block_samples"))

    @property
    def channels(self) -> tuple[str, ...]:
        """The block channels."""
        return tuple(self._described("channels"))

    @property
    def plant(self) -> PlantModel:
        """The plant model with the parameters the loop process last reported."""
        if self._plant is None:
            raise RuntimeError(f"rig {self.id}: its loop process has not started")
        return self._plant[2]

    @property
    def design_model(self) -> PlantSpec:
        """The plant model the rig's controllers are designed from, as the loop process last reported."""
        if self._model is None:
            raise RuntimeError(f"rig {self.id}: its loop process has not started")
        return self._model

    @property
    def running(self) -> bool:
        """True while the loop process runs its rig."""
        return self._process is not None and not self._ended.is_set() and self._process.poll() is None

    @property
    def answering(self) -> bool:
        """False while the watchdog finds the loop silent (no block for ``watchdog_blocks`` periods)."""
        return self.running and not self._stalled

    @property
    def trip(self) -> dict[str, Any] | None:
        """The latched trip: the loop process's, else the service's own (None when clear)."""
        return self._child_trip or self._latched

    @property
    def armed(self) -> bool:
        """Armed in the loop process, and not latched by the service."""
        return self._child_armed and self._latched is None

    def watchdog_timeout(self) -> float | None:
        """s without a block after which the rig trips (None: no watchdog)."""
        if not self.watchdog_blocks or self._hello is None:
            return None
        return self.watchdog_blocks * self.block_samples / self.rate * self._time_scale

    # ---- lifecycle ---------------------------------------------------------------------------------

    def spawn(
        self,
        epoch: float,
        phase: float,
        priority: int,
        trip: tuple[str, str] | None = None,
        kept: Kept | None = None,
    ) -> None:
        """Start the loop process; its rig's loop starts at once (see :meth:`Rig.start` for the arguments),
        tripped with ``(reason, cause)`` if given, with what a restart ``kept`` of the old process."""
        self._start = (epoch, phase, priority)
        ours, theirs = wire.pair()
        root = str(Path(__file__).resolve().parents[2])  # where ``backend`` is imported from
        path = os.environ.get("PYTHONPATH")
        env = {**os.environ, "PYTHONPATH": root if not path else os.pathsep.join((root, path))}
        self._process = subprocess.Popen(  # a fresh interpreter: nothing of this process's threads or state
            [sys.executable, "-m", "backend.rigs.process", str(theirs.fileno())],
            pass_fds=(theirs.fileno(),),
            env=env,
            stdin=subprocess.DEVNULL,
        )
        theirs.close()
        wire.send(ours, (self.config, epoch, phase, priority, trip, kept))
        self._sock = ours

    def connect(self, loop: asyncio.AbstractEventLoop) -> None:
        """Wait for the loop process's description, then read its messages on ``loop``, the service's
        event loop (call from its thread): the stream's frames go out from where the blocks arrive, with
        no thread in between. RigStartError if the process did not build its rig."""
        self._handshake()
        self._attach(loop)

    def _handshake(self) -> None:
        """Wait for the description (any thread)."""
        assert self._sock is not None and self._process is not None, "spawn first"
        self._sock.settimeout(START_TIMEOUT)
        first = wire.receive(self._sock)  # None on a timeout too
        self._sock.settimeout(None)
        if first is None or first[0] != "hello":
            self._process.kill()
            why = first[1] if first is not None else f"no answer (exit code {self._process.wait()})"
            raise RigStartError(f"rig {self.id}: the loop process did not start: {why}")
        self._hello = first[1]
        self.pid = self._hello["pid"]
        self._status = self._hello["status"]
        self._update(self._hello["state"])

    def _attach(self, loop: asyncio.AbstractEventLoop) -> None:
        """Read the process's messages and run the watchdog on ``loop`` (its thread)."""
        assert self._sock is not None
        self._loop = loop
        self._last_block = time.monotonic()
        loop.add_reader(self._sock.fileno(), self._readable)
        loop.call_soon(self._watch)

    def stop(self) -> None:
        """Stop the loop process (its rig leaves the outputs safe) and wait for it."""
        self._stopping = True
        if self._loop is not None and self._sock is not None and not self._loop.is_closed():
            with contextlib.suppress(ValueError, OSError):  # a restart's socket may already be closed
                self._loop.remove_reader(self._sock.fileno())
        if self._sock is not None and self.running:
            with contextlib.suppress(OSError), self._send_lock:
                wire.send(self._sock, (0, "stop", (), {}, None))
        elif self._process is not None and self._process.poll() is None:
            self._process.terminate()  # a restart under way: its rig's loop has not started
        if self._process is not None:
            try:
                self._process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                log.error("rig %s: the loop process did not stop; killing it", self.id)
                self._process.kill()
                self._process.wait(timeout=5)
        self._ended.set()
        if self._sock is not None:
            self._sock.close()

    def subscribe(self, callback: Callable[[BlockData], None]) -> Callable[[], None]:
        """Call ``callback`` with every block, in the event loop (so it must neither block nor wait for
        a command of this rig: the reply comes through the event loop); returns the unsubscribe."""
        return self._subscribers.add(callback)

    # ---- the watchdog (in the event loop) ----------------------------------------------------------

    def _watch(self) -> None:
        """Trip the rig when no block came for ``watchdog_blocks`` periods; runs again a quarter of that
        later. The event loop runs its readers before its timers, so blocks that arrived are read first."""
        if self._stopping or self._ended.is_set() or self._loop is None:
            return
        limit = self.watchdog_timeout()
        if limit is not None and self.ready.is_set() and not self._stalled:
            silent = time.monotonic() - self._last_block
            if silent > limit:
                self._stalled = True
                reason = f"the loop sent no block for {silent:.3g} s ({self.watchdog_blocks} block periods)"
                log.error("rig %s: %s", self.id, reason)
                self._latch("loop_stalled", reason, tell_loop=True)
        self._loop.call_later(limit / 4 if limit is not None else 1.0, self._watch)

    def _latch(self, cause: str, reason: str, *, tell_loop: bool) -> None:
        """Latch the service's own trip (the first one's description is kept), publish it, and (with
        ``tell_loop``) queue a latch in the loop process, which trips its rig when it runs again."""
        if self._latched is None:
            self._latched = {
                "reason": reason,
                "sample": self.samples,
                "time": self.samples / self.rate,
                "cause": cause,
            }
        self._publish_events([{"type": "trip", **self._latched}])
        if tell_loop and self.running:
            with contextlib.suppress(CommandError):
                self._request("latch", reason, cause, wait=False)

    # ---- messages from the loop process ----------------------------------------------------------------

    def _readable(self) -> None:
        """The event loop's callback: the socket has data, or the loop process closed it."""
        sock = self._sock
        assert sock is not None and self._loop is not None
        try:
            data = sock.recv(1 << 20, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._loop.remove_reader(sock.fileno())
            self._ended.set()
            self._loop.run_in_executor(None, self._end)  # it waits for the exit code, then restarts
            return
        for message in self._parser.feed(data):
            try:
                self._dispatch(message)
            except Exception:  # a subscriber's or a message's fault must not stop the reading
                log.exception("rig %s: a message from the loop process failed", self.id)

    def _dispatch(self, message: tuple[Any, ...]) -> None:
        if message[0] == "block":
            _, first, rows, raw, events, _, _, captures, state = message
            if state is not None:
                self._update(state)
            self._last_block = time.monotonic()
            if self._stalled:
                self._stalled = False
                log.warning("rig %s: the loop answers again (it stays tripped until an arm)", self.id)
                events = [{"type": "loop_answering", "sample": first}, *events]
            self.samples = first + rows
            self.captures.extend(captures)
            data = np.frombuffer(raw, dtype=np.float64).reshape(rows, len(self.channels))
            self._subscribers.publish(
                BlockData(
                    self.id, first, self.rate, data, self.channels, events, self.armed, self.trip is not None
                )
            )
        elif message[0] == "status":
            self._status = message[1]
        elif message[0] == "reply":
            _, ident, value, error, samples, state, status = message
            self.samples = samples
            self._update(state)
            self._status = status
            with self._lock:
                waiting = self._replies.pop(ident, None)
                abandoned = self._abandoned.pop(ident, None)
            method = waiting.method if waiting is not None else abandoned
            if method == "arm" and error is None:
                self._latched = None  # an explicit arm the loop carried out clears the service's trip
            if abandoned is not None:  # its caller was told 'pending': publish what became of it
                outcome = "done" if error is None else error[4].get("status", "refused")
                self._publish_events(
                    [{"type": "command_outcome", "id": ident, "command": abandoned, "status": outcome}]
                )
            if waiting is None:
                return
            if error is None:
                waiting.value = value
            else:
                waiting.error = CommandError(
                    error[0], error[1], kind=error[2], cause=error[3], details=error[4]
                )
            waiting.done.set()

    def _update(self, state: dict[str, Any]) -> None:
        self.setpoint = state["setpoint"]
        self._child_trip = state["trip"]  # before ``armed``: a reader that sees it disarmed finds the trip
        self._child_armed = state["armed"]
        self.previous_params = state["previous_params"]
        self._time_scale = state["time_scale"]
        name, params = state["plant"]
        if self._plant is None or self._plant[:2] != (name, params):
            self._plant = (name, params, build_plant(name, PLANTS[name][0].model_validate(params)))
        self._model = state["model"]
        self._trigger = state["trigger"]
        if state["ready"]:
            self.ready.set()

    def _publish_events(self, events: list[dict[str, Any]]) -> None:
        """Publish the service's own ``events`` in a block without samples."""
        none = np.zeros((0, len(self.channels)))
        tripped = self.trip is not None
        self._subscribers.publish(
            BlockData(self.id, self.samples, self.rate, none, self.channels, events, self.armed, tripped)
        )

    def _end(self) -> None:
        """The loop process's end of the socket closed (``_readable`` has set ``_ended``): it stopped, or
        it died; then it is restarted (an executor thread)."""
        with self._lock:
            replies, self._replies = list(self._replies.values()), {}
            self._abandoned.clear()
        for waiting in replies:
            waiting.error = CommandError("rig", "the rig's loop process ended", kind="unavailable")
            waiting.done.set()
        if self._stopping:
            return
        assert self._process is not None
        try:
            code: int | None = self._process.wait(timeout=2)
        except subprocess.TimeoutExpired:  # its socket closed, yet it runs on: end it
            self._process.kill()
            code = self._process.wait()
        reason = f"the loop process ended (exit code {code})"
        log.error("rig %s: %s", self.id, reason)
        self._child_armed = False
        self._latch("process_exit", reason, tell_loop=False)
        self._restart(code, reason)

    def _restart(self, code: int | None, reason: str) -> None:
        """Start a new loop process, its rig tripped with the old one's ``reason`` (cause
        ``process_exit``), unless it died :data:`RESTARTS` times within :data:`RESTART_WINDOW`."""
        now = time.monotonic()
        if len(self._restart_times) == RESTARTS and now - self._restart_times[0] < RESTART_WINDOW:
            log.error("rig %s: %d restarts within %g s: it stays down", self.id, RESTARTS, RESTART_WINDOW)
            return
        self._restart_times.append(now)
        if self._stopping:
            return
        old = self.pid
        assert self._sock is not None and self._loop is not None
        self._sock.close()
        self.ready.clear()
        self.captures.clear()  # the new process numbers its captures afresh
        self._parser = wire.Parser()
        try:
            kept = Kept(None if self._model is None else self._model.params, self._trigger)
            self.spawn(*self._start, trip=(reason, "process_exit"), kept=kept)
            self._handshake()
        except (RigStartError, OSError) as e:
            log.error("rig %s: the restart failed: %s", self.id, e)
            return
        if self._stopping:
            self.stop()
            return
        self.restarts += 1
        self.samples = 0
        self._ended.clear()
        log.warning("rig %s: loop process %s restarted as %s, tripped until an arm", self.id, old, self.pid)
        restart = {
            "type": "command",
            "command": "restart",
            "who": "service",
            "old": {"process": old, "exit_code": code},
            "new": {"process": self.pid, "trip": "process_exit"},
            "sample": 0,
            "time": 0.0,
        }
        loop = self._loop
        loop.call_soon_threadsafe(self._attach, loop)
        loop.call_soon_threadsafe(self._publish_events, [restart])

    # ---- requests ----------------------------------------------------------------------------------

    def _refuse(self, method: str) -> None:
        """Every command passes here, before it is sent: CommandError if the service refuses it."""
        if not self.running:
            raise CommandError("rig", "the rig's loop process is not running", kind="unavailable")
        self.exclusive.check(method)
        if self._stalled and method not in WHILE_STALLED:
            raise CommandError(
                "trip",
                f"the rig's loop does not answer (loop_stalled): {method} refused",
                kind="conflict",
                cause="loop_stalled",
            )
        latched = self._latched
        if latched is not None and method not in WHILE_TRIPPED:
            raise tripped(method.replace("_", " "), latched)

    def _request(self, method: str, *args: Any, wait: bool = True, **kwargs: Any) -> Any:
        """Call ``method`` in the loop process and (``wait``) return its answer; from any thread but the
        event loop's, which carries the answers. A command with a deadline that gets no answer by then
        (plus :data:`REPLY_GRACE`), or an e-stop none within :data:`ESTOP_WAIT`, answers pending."""
        if method != "announce":
            self._refuse(method)
        elif not self.running:
            raise CommandError("rig", "the rig's loop process is not running", kind="unavailable")
        assert self._sock is not None and self._loop is not None
        if wait and _running_loop() is self._loop:
            raise RuntimeError(f"rig {self.id}: {method} would wait for the event loop it blocks")
        deadline = None if method in NO_DEADLINE else time.monotonic() + COMMAND_TIMEOUT
        waiting = _Waiting(method)
        with self._lock:
            ident = next(self._ids)
            if wait:
                self._replies[ident] = waiting
        try:
            with self._send_lock:
                wire.send(self._sock, (ident, method, args, kwargs, deadline))
        except OSError:
            with self._lock:
                self._replies.pop(ident, None)
            raise CommandError("rig", "the rig's loop process is not running", kind="unavailable") from None
        if not wait:
            return None
        limit = ESTOP_WAIT if deadline is None else deadline + REPLY_GRACE - time.monotonic()
        if not waiting.done.wait(limit):
            with self._lock:
                abandoned = self._replies.pop(ident, None) is not None
                if abandoned:
                    self._abandoned[ident] = method
            if not abandoned:  # the reply came meanwhile: it is being handed over
                waiting.done.wait(COMMAND_TIMEOUT)
            else:
                when = "as soon as the loop runs" if deadline is None else "only if the loop took it in time"
                raise not_taken(
                    ident,
                    "pending",
                    f"command {ident} ({method}) is pending: the loop process has not answered; it takes "
                    f"effect {when}, and a command_outcome event says what became of it",
                )
        if waiting.error is not None:
            raise waiting.error
        return waiting.value

    def status(self) -> dict[str, Any]:
        """The rig's status from the service's copy (``loop.process``: the loop process's id; ``process``:
        whether it answers, the watchdog's timeout, the restarts); once that process has ended, the last
        status known, tripped."""
        running = self.running
        return {
            **self._status,
            "ready": running and self.ready.is_set(),
            "armed": self.armed,
            "tripped": self.trip is not None,
            "trip": self.trip,
            "setpoint": self.setpoint,
            "previous_params": self.previous_params,
            "samples": self.samples,
            "time": self.samples / self.rate,
            "process": {
                "pid": self.pid,
                "running": running,
                "answering": self.answering,
                "last_block_age": time.monotonic() - self._last_block,
                "watchdog_timeout": self.watchdog_timeout(),
                "restarts": self.restarts,
            },
        }

    def announce(self, event_type: str, **fields: Any) -> None:
        """Publish an event with the rig's next block (at once, alone, when its process has ended)."""
        try:
            self._request("announce", event_type, wait=False, **fields)
        except CommandError:
            self._publish_events([{"type": event_type, **fields}])

    def capture(self, capture_id: int) -> Capture:
        """A capture the loop process announced, by id."""
        for c in self.captures:
            if c.id == capture_id:
                return c
        raise KeyError(capture_id)

    def set_setpoint(self, position: float, who: str) -> dict[str, Any]:
        """See :meth:`Rig.set_setpoint`."""
        return dict(self._request("set_setpoint", position, who))

    def trigger(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.trigger`."""
        return dict(self._request("trigger", who))

    def set_trigger(self, config: TriggerConfig | None, who: str) -> dict[str, Any]:
        """See :meth:`Rig.set_trigger`."""
        return dict(self._request("set_trigger", config, who))

    def set_controller(
        self, name: str, params: dict[str, Any], who: str, force: bool = False, *, restore: bool = False
    ) -> dict[str, Any]:
        """See :meth:`Rig.set_controller`."""
        return dict(self._request("set_controller", name, params, who, force=force, restore=restore))

    def patch_params(self, params: dict[str, Any], who: str, force: bool = False) -> dict[str, Any]:
        """See :meth:`Rig.patch_params`."""
        return dict(self._request("patch_params", params, who, force=force))

    def set_design_model(self, params: dict[str, Any], who: str, force: bool = False) -> dict[str, Any]:
        """See :meth:`Rig.set_design_model`."""
        return dict(self._request("set_design_model", params, who, force=force))

    def undo_params(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.undo_params`."""
        return dict(self._request("undo_params", who))

    def redo_params(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.redo_params`."""
        return dict(self._request("redo_params", who))

    def arm(self, who: str, force: bool = False) -> dict[str, Any]:
        """See :meth:`Rig.arm`; it also clears the service's own trip, once the loop answers."""
        return dict(self._request("arm", who, force=force))

    def disarm(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.disarm`."""
        return dict(self._request("disarm", who))

    def estop(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.estop`. Unanswered within :data:`ESTOP_WAIT`, the service latches the trip
        itself (cause ``estop``) and answers pending: the e-stop waits for the loop, which takes it first
        thing when it runs again."""
        try:
            return dict(self._request("estop", who))
        except CommandError as e:
            if e.details.get("status") == "pending":
                self._latch("estop", f"e-stop by {who} (the loop has not answered)", tell_loop=False)
            raise

    def inject_fault(self, kind: str, duration: float, who: str) -> dict[str, Any]:
        """See :meth:`Rig.inject_fault`."""
        return dict(self._request("inject_fault", kind, duration, who))

    def set_disturbance(self, changes: dict[str, Any], who: str) -> dict[str, Any]:
        """See :meth:`Rig.set_disturbance`."""
        return dict(self._request("set_disturbance", changes, who))

    def set_time_scale(self, scale: float, who: str) -> dict[str, Any]:
        """See :meth:`Rig.set_time_scale`."""
        return dict(self._request("set_time_scale", scale, who))

    def reset_stats(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.reset_stats`."""
        return dict(self._request("reset_stats", who))

    def excite(self, excitation: Signal, who: str) -> dict[str, Any]:
        """See :meth:`Rig.excite`."""
        return dict(self._request("excite", excitation, who))

    def stop_excitation(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.stop_excitation`."""
        return dict(self._request("stop_excitation", who))

    def excitation_record(self) -> dict[str, Any]:
        """See :meth:`Rig.excitation_record`."""
        return dict(self._request("excitation_record"))


# ---- the loop process ------------------------------------------------------------------------------


def _serve(
    config: LiveRigConfig,
    epoch: float,
    phase: float,
    priority: int,
    trip: tuple[str, str] | None,
    kept: Kept | None,
    *,
    sock: socket.socket,
) -> None:
    """The loop process: build the rig (tripped with ``(reason, cause)`` if given, with the design
    model and the trigger a restart ``kept``, audited as the ``service``'s), start its loop, answer
    requests until told to stop, and send a status copy when none came for a while."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C reaches the service, which stops us
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    sys.setswitchinterval(SWITCH_INTERVAL)  # a request being answered yields to the loop within 0.2 ms
    logging.basicConfig(level=logging.WARNING, format=f"%(levelname)s rig {config.id}: %(message)s")
    outlet = wire.Outlet(sock)
    try:
        rig = build_rig(config)
    except Exception as e:
        outlet.send(("failed", f"{type(e).__name__}: {e}"))
        outlet.drain(5.0)
        return
    if kept is not None:  # before the latch, which refuses a new design model
        if kept.model is not None and kept.model != rig.design_model.params:
            rig.set_design_model(kept.model, "service")
        if kept.trigger is not None:
            rig.set_trigger(kept.trigger, "service")
    if trip is not None:
        rig.latch(*trip)  # before the loop starts: at once
    forwarder = _Forwarder(rig, outlet)
    rig.subscribe(forwarder)
    outlet.send(
        (
            "hello",
            {
                "pid": os.getpid(),
                "rate": rig.rate,
                "block_samples": rig.block_samples,
                "channels": rig.channels,
                "status": rig.status(),
                "state": _state(rig),
            },
        )
    )
    # the heap built so far leaves the cyclic collector's scans once the kernels have compiled
    rig.start(epoch, phase, warmed=threading.Barrier(1, action=gc.freeze), priority=priority)
    try:
        while True:
            if not select.select([sock], [], [], STATUS_INTERVAL)[0]:
                outlet.send(("status", rig.status()))
                continue
            request = wire.receive(sock)
            if request is None:
                break
            ident, method, args, kwargs, deadline = request
            if method == "stop":
                break
            value, error = _answer(rig, Ticket(ident, deadline), method, args, kwargs)
            forwarder.reply(ident, value, error)
    finally:
        rig.stop()


def _answer(
    rig: Rig, ticket: Ticket, method: str, args: tuple[Any, ...], kwargs: dict[str, Any]
) -> tuple[Any, Any]:
    """``(value, None)`` or ``(None, (field, detail, kind, cause, details))``: the loop never dies of a
    request, and never carries out one whose deadline passed before it was read or taken."""
    if method not in REQUESTS:
        return None, ("rig", f"unknown request {method!r}", "conflict", None, {})
    try:
        if ticket.deadline is not None and time.monotonic() > ticket.deadline:
            raise not_taken(
                ticket.id, "cancelled", f"command {ticket.id} was cancelled: it came after its deadline"
            )
        with ticketed(ticket):
            return getattr(rig, method)(*args, **kwargs), None
    except CommandError as e:
        return None, (e.field, e.detail, e.kind, e.cause, e.details)
    except Exception as e:
        log.exception("a %s request failed", method)
        return None, ("rig", f"the command failed: {e}", "conflict", None, {})


def _state(rig: Rig) -> dict[str, Any]:
    """What the service reads of the rig between requests."""
    return {
        "setpoint": rig.setpoint,
        "trip": rig.trip,
        "armed": rig.armed,
        "previous_params": rig.previous_params,
        "ready": rig.ready.is_set(),
        "time_scale": rig.time_scale,
        "plant": (rig.plant.name, rig.plant.params.model_dump(mode="json")),
        "model": rig.design_model,
        "trigger": rig.trigger_config,
    }


@dataclass(frozen=True)
class Kept:
    """What a restarted loop process keeps of the one that died: the design model's parameters (None:
    as configured) and the channel trigger's configuration (None: off)."""

    model: dict[str, Any] | None
    trigger: TriggerConfig | None


class _Forwarder:
    """The loop thread's subscriber: each block's samples as raw float64 bytes, its events, the captures
    they announce, and the rig's state when it changed since the last block sent."""

    def __init__(self, rig: Rig, outlet: wire.Outlet) -> None:
        self.rig = rig
        self.outlet = outlet
        self._state: dict[str, Any] | None = None
        self._order = threading.Lock()
        """Held from reading the state to sending it, by the loop thread (blocks) and the main thread
        (replies): the service gets the states in the order they were read, so a reply read before a
        trip never lands after the block that tripped (and stays)."""

    def __call__(self, block: BlockData) -> None:
        rig = self.rig
        captures = [rig.capture(int(e["id"])) for e in block.events if e.get("type") == "capture"]
        data = block.data
        if self.outlet.full:  # the service has not read for minutes: keep the events, drop the samples
            data = data[:0]
        raw = np.ascontiguousarray(data, dtype=np.float64).tobytes()
        with self._order:
            state = _state(rig)
            changed = state if state != self._state else None
            self._state = state
            message = (
                block.first,
                data.shape[0],
                raw,
                block.events,
                block.armed,
                block.tripped,
                captures,
                changed,
            )
            self.outlet.send(("block", *message))

    def reply(self, ident: int, value: Any, error: Any) -> None:
        """Main thread: the answer to request ``ident``, with the rig's state and status after it."""
        status = self.rig.status()  # the service lays its own copy of the state over the status's
        with self._order:
            self._state = _state(self.rig)
            self.outlet.send(("reply", ident, value, error, self.rig.samples, self._state, status))


def main() -> None:
    """``python -m backend.rigs.process FD``: the loop process on the socket FD; its first message says
    what to run (:meth:`RigProcess.spawn`)."""
    sock = socket.socket(fileno=int(sys.argv[1]))
    start = wire.receive(sock)
    if start is not None:
        _serve(*start, sock=sock)


if __name__ == "__main__":
    main()
