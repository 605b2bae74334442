"""A small Python client of a stagelab service, for scripts and tests (SI units throughout).

>>> with StagelabClient("http://127.0.0.1:8000", token="...") as api:
...     api.arm("solenoid-x")
...     api.setpoint("solenoid-x", 0.3e-3)          # m
...     with api.stream("solenoid-x", decimation=10) as s:
...         for item in s:
...             if isinstance(item, Frame):
...                 position = item.column(s.channels.index("position"))  # m
...                 break

REST errors raise :class:`ApiError` (``status``, ``detail``). The stream is the binary SLF1 format of
docs/stream.md over ``websockets``' sync client; the token goes in the ``Authorization`` header.
"""

from __future__ import annotations

import collections
import contextlib
import itertools
import json
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, cast

import httpx
import numpy as np
from numpy.typing import NDArray
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from backend.frames import FrameHeader, decode_frame

__all__ = ["ApiError", "Event", "Frame", "Reply", "StagelabClient", "Stream"]


class ApiError(Exception):
    """The service refused a request: HTTP ``status`` (0 for a stream reply) and its ``detail``."""

    def __init__(self, status: int, detail: Any) -> None:
        super().__init__(f"{status}: {detail}")
        self.status = status
        self.detail = detail


@dataclass(frozen=True)
class Frame:
    """One decoded SLF1 frame: its header, the samples (samples x channels, SI units) and the raw bytes."""

    header: FrameHeader
    samples: NDArray[np.float64]
    raw: bytes

    def column(self, index: int) -> NDArray[np.float64]:
        """One channel's samples (the hello's ``channels`` names the columns)."""
        return self.samples[:, index]

    def times(self) -> NDArray[np.float64]:
        """Time of every row in seconds since the rig started."""
        return self.header.times()


class Event(dict[str, Any]):
    """A rig event from the stream: ``event`` (command, armed, trip, capture, ...), ``sample``, ..."""


class Reply(dict[str, Any]):
    """The answer to a stream message: ``id``, ``ok``, ``result`` or ``error`` (``field``, ``message``)."""


class Stream:
    """A live stream of one rig: iterate it for :class:`Frame`, :class:`Event` and :class:`Reply` items.

    ``hello`` holds the first message (channels, units, sample rate in Hz, decimation). Use it as a
    context manager so the socket is closed.
    """

    def __init__(self, ws: ClientConnection, resources: contextlib.ExitStack | None = None) -> None:
        self._ws = ws
        self._resources = resources or contextlib.ExitStack()
        self._ids = itertools.count(1)
        self._pending: collections.deque[Frame | Event | Reply] = collections.deque()
        try:
            first = ws.recv(timeout=10.0)
            hello = json.loads(first) if isinstance(first, str) else None
            if not isinstance(hello, dict) or hello.get("type") != "hello":
                raise ApiError(0, f"expected a hello message, got {first!r:.200}")
        except BaseException:
            self.close()
            raise
        self.hello: dict[str, Any] = hello

    @property
    def channels(self) -> list[str]:
        """Channel names, in column order."""
        return list(self.hello["channels"])

    @property
    def units(self) -> dict[str, str]:
        """SI unit of every channel."""
        return dict(self.hello["units"])

    @property
    def sample_rate(self) -> float:
        """The rig's full sample rate in Hz."""
        return float(self.hello["sample_rate"])

    @property
    def connection(self) -> ClientConnection:
        """The underlying websockets connection (e.g. for ``close_code`` after the server closed it)."""
        return self._ws

    def __enter__(self) -> Stream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the socket (normal closure), within about a second even if the stream was not read lately.

        websockets' ``close()`` waits for the server's close frame, which queues behind the frames this
        client has not read; once more than ``max_queue`` of them wait, its reader pauses and the close
        would hang for ``close_timeout`` (10 s). So the close runs in a helper thread while this one
        discards what is still arriving.
        """
        closer = threading.Thread(target=self._ws.close, name="stagelab-stream-close", daemon=True)
        closer.start()
        deadline = time.monotonic() + 5.0
        while closer.is_alive() and time.monotonic() < deadline:
            try:
                self._ws.recv(timeout=0.05)
            except (TimeoutError, ConnectionClosed):
                closer.join(0.05)
            except RuntimeError:  # e.g. another thread is in recv(): let it drain
                closer.join(0.05)
        closer.join()
        self._pending.clear()
        self._resources.close()

    def __iter__(self) -> Iterator[Frame | Event | Reply]:
        while True:
            try:
                yield self.recv()
            except ConnectionClosed:
                return

    def _read(self, timeout: float | None) -> Frame | Event | Reply:
        message = self._ws.recv(timeout=timeout)
        if isinstance(message, bytes):
            header, samples = decode_frame(message)
            return Frame(header, samples, message)
        data = json.loads(message)
        if data.get("type") == "reply":
            return Reply(data)
        return Event(data)

    def recv(self, timeout: float | None = None) -> Frame | Event | Reply:
        """The next item; ``TimeoutError`` after ``timeout`` seconds, ``ConnectionClosed`` once closed."""
        if self._pending:
            return self._pending.popleft()
        return self._read(timeout)

    def next_frame(self, timeout: float | None = 5.0) -> Frame:
        """The next frame, discarding events and replies before it; ``TimeoutError`` after ``timeout`` s."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            item = self.recv(left)
            if isinstance(item, Frame):
                return item

    def send_command(
        self, command: str, *, wait: bool = True, timeout: float = 10.0, **args: Any
    ) -> Reply | Any:
        """Send ``{"type": "command", "command": command, **args}``; with ``wait``, return its :class:`Reply`.

        Commands: ``setpoint`` (position, m), ``controller`` (name, params), ``params`` (params),
        ``arm``, ``disarm``, ``estop``, ``trigger``. Frames and events that arrive while waiting stay
        queued for the iterator. Without ``wait``, return the message id (its reply comes in the stream).
        """
        return self._send({"type": "command", "command": command, **args}, wait, timeout)

    def configure(
        self, *, decimation: int | None = None, max_rate: float | None = None, timeout: float = 10.0
    ) -> Reply:
        """Change the decimation live (or set it from ``max_rate`` in Hz); returns the reply."""
        message: dict[str, Any] = {"type": "config"}
        if decimation is not None:
            message["decimation"] = decimation
        if max_rate is not None:
            message["max_rate"] = max_rate
        return cast(Reply, self._send(message, True, timeout))

    def _send(self, message: dict[str, Any], wait: bool, timeout: float) -> Reply | Any:
        request_id = message.setdefault("id", next(self._ids))
        self._ws.send(json.dumps(message, allow_nan=False))
        if not wait:
            return request_id
        deadline = time.monotonic() + timeout
        held: list[Frame | Event | Reply] = []
        try:
            while True:
                item = self._read(max(0.0, deadline - time.monotonic()))
                if isinstance(item, Reply) and item.get("id") == request_id:
                    return item
                held.append(item)
        finally:
            self._pending.extend(held)


class StagelabClient:
    """REST and stream client of a stagelab service at ``base_url`` (``token``: the operator token, or None).

    Rig ids are those of ``rigs()``. Positions are in metres, durations in seconds, rates in Hz.
    """

    def __init__(self, base_url: str, token: str | None = None, *, timeout: float = 30.0) -> None:
        self.base_url = base_url.rstrip("/")
        self.token = token
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.base_url, headers=headers, timeout=timeout)

    def __enter__(self) -> StagelabClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the HTTP connection pool."""
        self._http.close()

    def _call(self, method: str, path: str, body: Any = None) -> Any:
        response = self._http.request(method, path, json=body)
        if response.status_code >= 400:
            try:
                detail = response.json().get("detail", response.text)
            except (ValueError, AttributeError):
                detail = response.text
            raise ApiError(response.status_code, detail)
        return response.json()

    # ---- service ---------------------------------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        """Liveness of the service and its rigs' loops."""
        return cast(dict[str, Any], self._call("GET", "/api/health"))

    def session(self) -> str:
        """``operator`` or ``anonymous``: what the token allows."""
        return str(self._call("GET", "/api/session")["role"])

    def catalog(self) -> dict[str, Any]:
        """Plants, controllers (JSON Schemas with bounds and units, defaults) and shaper kinds."""
        return cast(dict[str, Any], self._call("GET", "/api/catalog"))

    # ---- rigs ------------------------------------------------------------------------------------------

    def rigs(self) -> list[dict[str, Any]]:
        """Every rig's status."""
        return cast(list[dict[str, Any]], self._call("GET", "/api/rigs"))

    def rig(self, rig_id: str) -> dict[str, Any]:
        """One rig's status: armed, tripped, controller, ``setpoint``/``position`` (m), loop timing (s)."""
        return cast(dict[str, Any], self._call("GET", f"/api/rigs/{rig_id}"))

    def set_controller(
        self, rig_id: str, name: str, params: dict[str, Any] | None = None, *, force: bool = False
    ) -> dict[str, Any]:
        """Switch to controller ``name`` (missing ``params``: defaults), bumpless, at the next sample;
        ApiError(409) while tripped, or when the armed loop would be unstable at the rig's rate (unless
        ``force``)."""
        body = {"name": name, "params": params or {}, "force": force}
        return cast(dict[str, Any], self._call("PUT", f"/api/rigs/{rig_id}/controller", body))

    def patch_params(self, rig_id: str, params: dict[str, Any], *, force: bool = False) -> dict[str, Any]:
        """Retune the active controller; invalid values raise ApiError(422) and leave the old ones, a retune
        that would make the armed loop unstable at the rig's rate ApiError(409) (unless ``force``)."""
        body = {"params": params, "force": force}
        return cast(dict[str, Any], self._call("PATCH", f"/api/rigs/{rig_id}/controller/params", body))

    def undo_params(self, rig_id: str) -> dict[str, Any]:
        """Return to the controller before the last change (multi-level); ApiError(409) when none."""
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/controller/undo"))

    def redo_params(self, rig_id: str) -> dict[str, Any]:
        """Re-apply the change the last undo took back; ApiError(409) when none."""
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/controller/redo"))

    def setpoint(self, rig_id: str, position: float) -> dict[str, Any]:
        """Move the set point to ``position`` metres (within the rig's travel); starts a capture."""
        return cast(
            dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/setpoint", {"position": position})
        )

    def trigger(self, rig_id: str) -> dict[str, Any]:
        """Trigger a capture now."""
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/trigger"))

    def arm(self, rig_id: str, *, force: bool = False) -> dict[str, Any]:
        """Arm without moving the stage (the set point is reset to the measured position); clears a latched
        trip. ApiError(409) while the trip's cause persists, or when the design is unstable at the rig's
        rate (unless ``force``)."""
        body = {"force": True} if force else None
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/arm", body))

    def disarm(self, rig_id: str) -> dict[str, Any]:
        """Disarm: safe outputs from the next sample on."""
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/disarm"))

    def estop(self, rig_id: str) -> dict[str, Any]:
        """Emergency stop: safe outputs, latched until ``arm``."""
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/estop"))

    def estop_all(self) -> dict[str, Any]:
        """Emergency stop of every rig: ``{"stopped": all done, "rigs": {id: {"status": "done" | "pending"
        | "refused", "sample", "tripped", ...}}}``."""
        return cast(dict[str, Any], self._call("POST", "/api/estop"))

    def fault(self, rig_id: str, kind: str, duration: float) -> dict[str, Any]:
        """Inject a fault (``sensor_nan``, ``sensor_stuck``, ``converter_timeout``) for ``duration`` s."""
        return cast(
            dict[str, Any],
            self._call("POST", f"/api/rigs/{rig_id}/faults", {"kind": kind, "duration": duration}),
        )

    def disturbance(
        self, rig_id: str, plant: dict[str, Any] | None = None, noise_std: float | None = None
    ) -> dict[str, Any]:
        """Change plant parameters (e.g. ``{"coulomb": 1.3}``, SI units) and/or the sensor noise (m rms)."""
        body: dict[str, Any] = {"plant": plant or {}}
        if noise_std is not None:
            body["noise_std"] = noise_std
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/disturbances", body))

    def time_scale(self, rig_id: str, scale: float) -> dict[str, Any]:
        """Slow motion: ``scale`` wall seconds per simulated second (1 to 1000)."""
        return cast(
            dict[str, Any], self._call("PUT", f"/api/rigs/{rig_id}/time_scale", {"time_scale": scale})
        )

    def reset_loop_stats(self, rig_id: str) -> dict[str, Any]:
        """Restart the loop timing statistics of ``rig_id`` (blocks, overruns, lateness, CPU share)."""
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/loop/reset"))

    def captures(self, rig_id: str) -> list[dict[str, Any]]:
        """The latest captures' summaries (metrics, trigger sample), oldest first."""
        return cast(list[dict[str, Any]], self._call("GET", f"/api/rigs/{rig_id}/captures"))

    def capture(self, rig_id: str, capture_id: int) -> dict[str, Any]:
        """One capture with its full-rate samples: ``data`` maps each channel to a list (SI units)."""
        return cast(dict[str, Any], self._call("GET", f"/api/rigs/{rig_id}/captures/{capture_id}"))

    def stored_captures(self, rig_id: str | None = None, limit: int = 100) -> list[dict[str, Any]]:
        """The records store's captures (steps and channel triggers: ``source``), newest first."""
        query = f"?limit={limit}" + (f"&rig={rig_id}" if rig_id else "")
        return cast(list[dict[str, Any]], self._call("GET", f"/api/captures{query}"))

    def capture_data(self, capture_id: int, fmt: str = "csv") -> bytes:
        """A stored capture's samples as ``csv`` (units in the header), ``mat`` (MATLAB 5) or ``parquet``
        (units in the fields' metadata) bytes."""
        return self._download(f"/api/captures/{capture_id}/data.{fmt}")

    # ---- the recorder: channel trigger, long recordings (docs/recorder.md) -------------------------------

    def set_trigger(self, rig_id: str, channel: str, level: float, **options: Any) -> dict[str, Any]:
        """Set the channel trigger: ``level`` in ``channel``'s unit; ``options``: ``edge`` (rising,
        falling, either), ``pre`` and ``post`` (s), ``mode`` (single, normal, auto), ``holdoff`` and
        ``auto_timeout`` (s). Each firing is a capture with ``source: trigger``."""
        body = {"channel": channel, "level": level, **options}
        return cast(dict[str, Any], self._call("PUT", f"/api/rigs/{rig_id}/trigger/config", body))

    def clear_trigger(self, rig_id: str) -> dict[str, Any]:
        """Turn the channel trigger off."""
        return cast(dict[str, Any], self._call("DELETE", f"/api/rigs/{rig_id}/trigger/config"))

    def trigger_state(self, rig_id: str) -> dict[str, Any] | None:
        """The channel trigger's configuration, state and firings (None when off)."""
        return cast(dict[str, Any] | None, self._call("GET", f"/api/rigs/{rig_id}/trigger/config"))

    def start_recording(
        self, rig_id: str, channels: list[str] | None = None, **limits: Any
    ) -> dict[str, Any]:
        """Record ``channels`` (default all) of every sample to Parquet; ``limits``: ``max_duration`` (s),
        ``max_bytes``, ``part_duration`` (s). The recording's state (its ``id``)."""
        body = {"channels": channels, **limits}
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/recordings", body))

    def stop_recording(self, recording_id: int) -> dict[str, Any]:
        """End a recording under way; its final state."""
        return cast(dict[str, Any], self._call("POST", f"/api/recordings/{recording_id}/stop"))

    def recording(self, recording_id: int) -> dict[str, Any]:
        """A recording's state: samples, parts, bytes, gaps, events, the rig's configuration."""
        return cast(dict[str, Any], self._call("GET", f"/api/recordings/{recording_id}"))

    def recordings(self, rig_id: str | None = None) -> list[dict[str, Any]]:
        """The latest recordings, newest first."""
        return cast(
            list[dict[str, Any]], self._call("GET", "/api/recordings" + (f"?rig={rig_id}" if rig_id else ""))
        )

    def recording_data(self, recording_id: int, fmt: str = "parquet") -> bytes:
        """A recording as ``parquet`` (as written, one file), ``csv`` or ``mat`` bytes."""
        return self._download(f"/api/recordings/{recording_id}/data.{fmt}")

    def _download(self, path: str) -> bytes:
        response = self._http.get(path)
        if response.status_code >= 400:
            raise ApiError(response.status_code, response.text)
        return response.content

    def stream_clients(self, rig_id: str) -> dict[str, Any]:
        """Who is watching ``rig_id``: each stream client's decimation, queue, frames sent and dropped."""
        return cast(dict[str, Any], self._call("GET", f"/api/rigs/{rig_id}/stream"))

    # ---- identification ------------------------------------------------------------------------------

    def identify(self, rig_id: str, spec: dict[str, Any]) -> int:
        """Start an identification on an armed rig (``{"excitation": {...}, "fit": {...}, "points": n}``,
        as ``stagelab identify`` without the plant, controller and sensor); its id."""
        return int(self._call("POST", f"/api/rigs/{rig_id}/identifications", spec)["id"])

    def preview_model(
        self, rig_id: str, identification: int | None = None, params: dict[str, Any] | None = None
    ) -> dict[str, Any]:
        """What designing the rig's controllers from the model an identification measured (and/or plant
        ``params``, SI) would change: the redesigned controller, its sampled-data check at the rig's
        rate and a predicted step of it and of today's controller, on the measured model."""
        body = {"identification": identification, "params": params or {}}
        return cast(dict[str, Any], self._call("POST", f"/api/rigs/{rig_id}/model/preview", body))

    def use_model(
        self,
        rig_id: str,
        identification: int | None = None,
        params: dict[str, Any] | None = None,
        *,
        force: bool = False,
    ) -> dict[str, Any]:
        """Design the rig's controllers from the model an identification measured (and/or plant
        ``params``, SI); the active controller is redesigned at once. ApiError(409) while tripped, or
        (unless ``force``) when the redesign is unstable at the rig's rate; ``undo_params`` undoes it."""
        body = {"identification": identification, "params": params or {}, "force": force}
        return cast(dict[str, Any], self._call("PUT", f"/api/rigs/{rig_id}/model", body))

    def identification(self, identification_id: int) -> dict[str, Any]:
        """An identification's state and progress, and once estimated its ``result`` (the identify
        contract: frequencies in Hz, responses, coherence, fit, margins)."""
        return cast(dict[str, Any], self._call("GET", f"/api/identifications/{identification_id}"))

    def cancel_identification(self, identification_id: int) -> dict[str, Any]:
        """End an identification's excitation now (what was measured is kept)."""
        return cast(dict[str, Any], self._call("POST", f"/api/identifications/{identification_id}/cancel"))

    def identification_data(self, identification_id: int, fmt: str = "csv") -> bytes:
        """What an identification recorded (excitation, set point, position, plant inputs at the loop
        rate) as ``csv`` (units in the header) or ``mat`` (MATLAB 5) bytes."""
        return self._download(f"/api/identifications/{identification_id}/data.{fmt}")

    def wait_identification(
        self, identification_id: int, timeout: float = 600.0, poll: float = 0.25
    ) -> dict[str, Any]:
        """Poll an identification until it ends (TimeoutError after ``timeout`` s); its final state."""
        return self._wait(lambda: self.identification(identification_id), "identification", timeout, poll)

    # ---- experiments -----------------------------------------------------------------------------------

    def start_experiment(self, rig_id: str, spec: dict[str, Any]) -> int:
        """Start a step-response experiment (``{"controllers": [{"name", "params", "label"}, ...],
        "setpoints": [m], "repeats": n, ...}``, or ``"controller"`` for one); its id."""
        return int(self._call("POST", f"/api/rigs/{rig_id}/experiments", spec)["id"])

    def experiment(self, experiment_id: int) -> dict[str, Any]:
        """An experiment's state, progress, runs and summary table (a row per controller and set point)."""
        return cast(dict[str, Any], self._call("GET", f"/api/experiments/{experiment_id}"))

    def cancel_experiment(self, experiment_id: int) -> dict[str, Any]:
        """Stop an experiment at its next motion (completed runs are kept)."""
        return cast(dict[str, Any], self._call("POST", f"/api/experiments/{experiment_id}/cancel"))

    def wait_experiment(
        self, experiment_id: int, timeout: float = 600.0, poll: float = 0.25
    ) -> dict[str, Any]:
        """Poll an experiment until it ends (TimeoutError after ``timeout`` s); its final state."""
        return self._wait(lambda: self.experiment(experiment_id), "experiment", timeout, poll)

    def experiment_data(self, experiment_id: int) -> bytes:
        """The whole experiment as zip bytes: ``experiment.json``, ``table.csv``, every run's CSV and .mat."""
        return self._download(f"/api/experiments/{experiment_id}/data.zip")

    @staticmethod
    def _wait(fetch: Callable[[], dict[str, Any]], what: str, timeout: float, poll: float) -> dict[str, Any]:
        """Poll ``fetch`` until its ``status`` is no longer running; TimeoutError after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            state = fetch()
            if state["status"] != "running":
                return state
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what} {state.get('id', '')} still runs after {timeout} s")
            time.sleep(poll)

    # ---- offline ---------------------------------------------------------------------------------------

    def simulate(self, scenario: dict[str, Any]) -> dict[str, Any]:
        """Run a scenario (the library's JSON contract) offline and return its result."""
        return cast(dict[str, Any], self._call("POST", "/api/simulations", scenario))

    def linearize(self, request: dict[str, Any]) -> dict[str, Any]:
        """Linear analysis: poles, sampled poles, DC gain, dominant mode, ZV shaper."""
        return cast(dict[str, Any], self._call("POST", "/api/analysis/linearize", request))

    # ---- stream ----------------------------------------------------------------------------------------

    def stream_url(self, rig_id: str, decimation: int | None = None, max_rate: float | None = None) -> str:
        """The ``ws://`` (or ``wss://``) URL of a rig's stream."""
        base = "ws" + self.base_url.removeprefix("http")
        query = f"?decimation={decimation}" if decimation is not None else ""
        query = f"?max_rate={max_rate}" if max_rate is not None else query
        return f"{base}/api/rigs/{rig_id}/stream{query}"

    def stream(
        self,
        rig_id: str,
        decimation: int = 1,
        *,
        max_rate: float | None = None,
        origin: str | None = None,
        open_timeout: float = 10.0,
        **options: Any,
    ) -> Stream:
        """Open a rig's live stream (every ``decimation``-th sample, or at most ``max_rate`` Hz).

        ``options`` go to ``websockets.sync.client.connect`` (e.g. ``max_queue``, ``sock``). A refused
        handshake raises ``websockets.exceptions.InvalidStatus``.
        """
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        url = self.stream_url(rig_id, None if max_rate is not None else decimation, max_rate)
        with contextlib.ExitStack() as resources:
            ws = connect(
                url,
                additional_headers=headers,
                origin=cast(Any, origin),
                compression=None,
                open_timeout=open_timeout,
                **options,
            )
            resources.callback(ws.close)
            stream = Stream(ws, resources.pop_all())
        return stream
