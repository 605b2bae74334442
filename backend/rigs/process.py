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

- service -> rig: requests ``(id, method, args, kwargs)``, answered in order by the child's main thread;
- rig -> service, in order: ``("hello", description)`` once the rig is built; ``("block", first, rows,
  samples as float64 bytes, events, armed, tripped, captures, state)`` for every published block, with
  the captures its events announce and the state the service reads when it changed (else None);
  ``("reply", id, value, error, samples, state)``.

A reply's state is read after its command took effect and every later block's is newer, so a caller
sees its own command in ``setpoint``, ``armed`` and ``trip`` at once. The child stops its rig (safe
outputs) when asked, on SIGTERM, and when the service's end of the socket closes: no loop outlives its
service. When the child dies, the rig reads as tripped (cause ``process_exit``) and refuses commands.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import gc
import itertools
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from backend.rigs import wire
from backend.rigs.build import build_rig
from backend.rigs.config import LiveRigConfig
from backend.rigs.pacing import SWITCH_INTERVAL
from backend.rigs.rig import (
    CAPTURES_KEPT,
    COMMAND_TIMEOUT,
    BlockData,
    Capture,
    CommandError,
    Reply,
    Rig,
    Subscribers,
)
from simulation.plants import PLANTS, build_plant
from simulation.plants.base import PlantModel

START_TIMEOUT = 120.0
"""s a loop process may take to import and build its rig."""
REQUESTS = frozenset(
    {
        "set_setpoint",
        "trigger",
        "set_controller",
        "patch_params",
        "undo_params",
        "redo_params",
        "arm",
        "disarm",
        "estop",
        "inject_fault",
        "set_disturbance",
        "set_time_scale",
        "reset_stats",
        "announce",
        "status",
    }
)
"""The rig methods the service may call in the loop process."""

log = logging.getLogger(__name__)


def _running_loop() -> asyncio.AbstractEventLoop | None:
    try:
        return asyncio.get_running_loop()
    except RuntimeError:
        return None


class RigStartError(RuntimeError):
    """A loop process that did not build its rig (the message says why)."""


class RigProcess:
    """The service's side of a rig running in its own process (see the module docstring)."""

    def __init__(self, config: LiveRigConfig) -> None:
        self.config = config
        self.ready = threading.Event()
        self.captures: collections.deque[Capture] = collections.deque(maxlen=CAPTURES_KEPT)
        self.setpoint = config.initial_position
        self.armed = False
        self.trip: dict[str, Any] | None = None
        self.samples = 0
        self.previous_params: dict[str, Any] | None = None
        self.pid: int | None = None
        """The loop process's id (None until it started)."""
        self._hello: dict[str, Any] | None = None
        self._plant: tuple[str, dict[str, Any], PlantModel] | None = None
        self._status: dict[str, Any] = {}
        self._process: subprocess.Popen[bytes] | None = None
        self._sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._parser = wire.Parser()
        self._subscribers = Subscribers(config.id)
        self._replies: dict[int, Reply] = {}
        self._ids = itertools.count(1)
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
    def running(self) -> bool:
        """True while the loop process runs its rig."""
        return self._process is not None and not self._ended.is_set() and self._process.poll() is None

    # ---- lifecycle ---------------------------------------------------------------------------------

    def spawn(self, epoch: float, phase: float, priority: int) -> None:
        """Start the loop process; its rig's loop starts at once (see :meth:`Rig.start` for the arguments)."""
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
        wire.send(ours, (self.config, epoch, phase, priority))
        self._sock = ours

    def connect(self, loop: asyncio.AbstractEventLoop) -> None:
        """Wait for the loop process's description, then read its messages on ``loop``, the service's
        event loop (call from its thread): the stream's frames go out from where the blocks arrive, with
        no thread in between. RigStartError if the process did not build its rig."""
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
        self._loop = loop
        loop.add_reader(self._sock.fileno(), self._readable)

    def stop(self) -> None:
        """Stop the loop process (its rig leaves the outputs safe) and wait for it."""
        self._stopping = True
        if self._loop is not None and self._sock is not None and not self._loop.is_closed():
            self._loop.remove_reader(self._sock.fileno())
        if self._sock is not None and self.running:
            with contextlib.suppress(OSError), self._send_lock:
                wire.send(self._sock, (0, "stop", (), {}))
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

    # ---- messages from the loop process ----------------------------------------------------------------

    def _readable(self) -> None:
        """The event loop's callback: the socket has data, or the loop process closed it."""
        assert self._sock is not None and self._loop is not None
        try:
            data = self._sock.recv(1 << 20, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._loop.remove_reader(self._sock.fileno())
            self._ended.set()
            self._loop.run_in_executor(None, self._end)  # it waits for the exit code
            return
        for message in self._parser.feed(data):
            try:
                self._dispatch(message)
            except Exception:  # a subscriber's or a message's fault must not stop the reading
                log.exception("rig %s: a message from the loop process failed", self.id)

    def _dispatch(self, message: tuple[Any, ...]) -> None:
        if message[0] == "block":
            _, first, rows, raw, events, armed, tripped, captures, state = message
            if state is not None:
                self._update(state)
            self.samples = first + rows
            self.captures.extend(captures)
            data = np.frombuffer(raw, dtype=np.float64).reshape(rows, len(self.channels))
            self._subscribers.publish(
                BlockData(self.id, first, self.rate, data, self.channels, events, armed, tripped)
            )
        elif message[0] == "reply":
            _, ident, value, error, samples, state = message
            self.samples = samples
            self._update(state)
            with self._lock:
                reply = self._replies.pop(ident, None)
            if reply is None:
                return
            if error is None:
                reply.set(value)
            else:
                reply.fail(CommandError(error[0], error[1], kind=error[2], cause=error[3]))

    def _update(self, state: dict[str, Any]) -> None:
        self.setpoint = state["setpoint"]
        self.trip = state["trip"]  # before ``armed``: a reader that sees it disarmed finds the trip
        self.armed = state["armed"]
        self.previous_params = state["previous_params"]
        name, params = state["plant"]
        if self._plant is None or self._plant[:2] != (name, params):
            self._plant = (name, params, build_plant(name, PLANTS[name][0].model_validate(params)))
        if state["ready"]:
            self.ready.set()

    def _publish_events(self, events: list[dict[str, Any]]) -> None:
        """Publish ``events`` in a block without samples (the loop process is gone)."""
        none = np.zeros((0, len(self.channels)))
        self._subscribers.publish(
            BlockData(self.id, self.samples, self.rate, none, self.channels, events, False, True)
        )

    def _end(self) -> None:
        """The loop process's end of the socket closed (``_readable`` has set ``_ended``): it stopped, or
        it died."""
        with self._lock:
            replies, self._replies = list(self._replies.values()), {}
        for reply in replies:
            reply.fail(CommandError("rig", "the rig's loop process ended", kind="unavailable"))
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
        self.trip = {
            "reason": reason,
            "sample": self.samples,
            "time": self.samples / self.rate,
            "cause": "process_exit",
        }
        self.armed = False
        self._publish_events([{"type": "trip", **self.trip}])

    # ---- requests ----------------------------------------------------------------------------------

    def _request(self, method: str, *args: Any, wait: bool = True, **kwargs: Any) -> Any:
        """Call ``method`` in the loop process and (``wait``) return its answer; from any thread but the
        event loop's, which carries the answers."""
        if not self.running:
            raise CommandError("rig", "the rig's loop process is not running", kind="unavailable")
        assert self._sock is not None and self._loop is not None
        if wait and _running_loop() is self._loop:
            raise RuntimeError(f"rig {self.id}: {method} would wait for the event loop it blocks")
        reply = Reply()
        with self._lock:
            ident = next(self._ids)
            if wait:
                self._replies[ident] = reply
        try:
            with self._send_lock:
                wire.send(self._sock, (ident, method, args, kwargs))
        except OSError:
            with self._lock:
                self._replies.pop(ident, None)
            raise CommandError("rig", "the rig's loop process is not running", kind="unavailable") from None
        return reply.wait(COMMAND_TIMEOUT + 2.0) if wait else None

    def status(self) -> dict[str, Any]:
        """The rig's status (``loop.process``: the loop process's id); once that process has ended, the
        last status known, tripped."""
        if self.running:
            with contextlib.suppress(CommandError):  # it ended meanwhile: the last status known
                self._status = self._request("status")
        if self.running:
            return self._status
        return {
            **self._status,
            "ready": False,
            "armed": False,
            "tripped": self.trip is not None,
            "trip": self.trip,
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

    def set_controller(
        self, name: str, params: dict[str, Any], who: str, force: bool = False
    ) -> dict[str, Any]:
        """See :meth:`Rig.set_controller`."""
        return dict(self._request("set_controller", name, params, who, force=force))

    def patch_params(self, params: dict[str, Any], who: str, force: bool = False) -> dict[str, Any]:
        """See :meth:`Rig.patch_params`."""
        return dict(self._request("patch_params", params, who, force=force))

    def undo_params(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.undo_params`."""
        return dict(self._request("undo_params", who))

    def redo_params(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.redo_params`."""
        return dict(self._request("redo_params", who))

    def arm(self, who: str, force: bool = False) -> dict[str, Any]:
        """See :meth:`Rig.arm`."""
        return dict(self._request("arm", who, force=force))

    def disarm(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.disarm`."""
        return dict(self._request("disarm", who))

    def estop(self, who: str) -> dict[str, Any]:
        """See :meth:`Rig.estop`."""
        return dict(self._request("estop", who))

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


# ---- the loop process ------------------------------------------------------------------------------


def _serve(config: LiveRigConfig, epoch: float, phase: float, priority: int, *, sock: socket.socket) -> None:
    """The loop process: build the rig, start its loop, answer requests until told to stop."""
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
    rig.subscribe(_Forwarder(rig, outlet))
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
        while (request := wire.receive(sock)) is not None:
            ident, method, args, kwargs = request
            if method == "stop":
                break
            value, error = _answer(rig, method, args, kwargs)
            outlet.send(("reply", ident, value, error, rig.samples, _state(rig)))
    finally:
        rig.stop()


def _answer(rig: Rig, method: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> tuple[Any, Any]:
    """``(value, None)`` or ``(None, (field, detail, kind, cause))``: the loop never dies of a request."""
    if method not in REQUESTS:
        return None, ("rig", f"unknown request {method!r}", "conflict", None)
    try:
        return getattr(rig, method)(*args, **kwargs), None
    except CommandError as e:
        return None, (e.field, e.detail, e.kind, e.cause)
    except Exception as e:
        log.exception("a %s request failed", method)
        return None, ("rig", f"the command failed: {e}", "conflict", None)


def _state(rig: Rig) -> dict[str, Any]:
    """What the service reads of the rig between requests."""
    return {
        "setpoint": rig.setpoint,
        "trip": rig.trip,
        "armed": rig.armed,
        "previous_params": rig.previous_params,
        "ready": rig.ready.is_set(),
        "plant": (rig.plant.name, rig.plant.params.model_dump(mode="json")),
    }


class _Forwarder:
    """The loop thread's subscriber: each block's samples as raw float64 bytes, its events, the captures
    they announce, and the rig's state when it changed since the last block sent."""

    def __init__(self, rig: Rig, outlet: wire.Outlet) -> None:
        self.rig = rig
        self.outlet = outlet
        self._state: dict[str, Any] | None = None

    def __call__(self, block: BlockData) -> None:
        rig = self.rig
        captures = [rig.capture(int(e["id"])) for e in block.events if e.get("type") == "capture"]
        data = block.data
        if self.outlet.full:  # the service has not read for minutes: keep the events, drop the samples
            data = data[:0]
        state = _state(rig)
        changed = state if state != self._state else None
        self._state = state
        raw = np.ascontiguousarray(data, dtype=np.float64).tobytes()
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


def main() -> None:
    """``python -m backend.rigs.process FD``: the loop process on the socket FD; its first message says
    what to run (:meth:`RigProcess.spawn`)."""
    sock = socket.socket(fileno=int(sys.argv[1]))
    start = wire.receive(sock)
    if start is not None:
        _serve(*start, sock=sock)


if __name__ == "__main__":
    main()
