"""The 3D view: a viser scene of every rig's stage, following its measured position (docs/scene.md).

viser runs its own HTTP and WebSocket server in a thread with its own event loop. :class:`StageScene`
binds it to loopback only and closes (1008) every WebSocket that does not carry :data:`PROXY_HEADER` with
this process's secret, which only the backend's proxy under ``/scene/`` adds (:mod:`backend.api.scene`):
another local program or page that finds the port gets nothing. The thread that publishes a rig's
blocks only stores the newest measured position of each block (one float); an updater thread moves the
scene at most :data:`FRAME_RATE` times a second. Displacements are drawn exaggerated by a factor per
rig, so that µm travel shows as cm; the factor is written in the scene and reported by
:meth:`StageScene.status`. The scene has no controls.
"""

from __future__ import annotations

import asyncio
import hmac
import math
import secrets
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import viser
from viser import _messages as viser_messages
from viser.infra import WebsockClientConnection
from websockets.asyncio.server import ServerConnection

from backend.rigs.live import LiveRig
from backend.rigs.rig import BlockData

HOST = "127.0.0.1"
PROXY_HEADER = "X-Stagelab-Proxy"
"""Handshake header in which the backend's proxy shows viser the secret (:attr:`StageScene.secret`)."""
FRAME_RATE = 30.0
"""Hz: scene updates per second, at most."""
TEXT_EVERY = 6
"""The position text is rewritten every 6th frame (5 Hz), slow enough to read."""
SHOWN_TRAVEL = 0.02
"""m in the scene: the farther travel limit of a rig is drawn at most this far from its origin."""
SPACING = 0.12
"""m between the stages in the scene, along y."""
UNITS = {"m": (1.0, "m"), "mm": (1e3, "mm"), "um": (1e6, "µm"), "nm": (1e9, "nm")}
ALONG_X = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)
"""Quaternion (w, x, y, z) that turns a viser cylinder's axis from z to x."""
STEEL, COPPER, FRAME, TARGET = (150, 155, 165), (190, 110, 50), (90, 100, 120), (200, 40, 40)


def exaggeration(travel: tuple[float, float]) -> float:
    """The largest factor 1, 2 or 5 x 10^k that draws the farther travel limit (m) within SHOWN_TRAVEL."""
    exact = SHOWN_TRAVEL / max(abs(travel[0]), abs(travel[1]))
    decade = 10.0 ** math.floor(math.log10(exact))
    return max(m * decade for m in (1.0, 2.0, 5.0, 10.0) if m * decade <= exact * (1 + 1e-9))


def _solenoid(scene: viser.SceneApi, root: str) -> None:
    """Push-pull dual solenoid: two fixed coils on x, the plunger (moving) between them."""
    scene.add_box(f"{root}/base", FRAME, (0.13, 0.04, 0.004), position=(0.0, 0.0, -0.016))
    for side, x in (("left", -0.035), ("right", 0.035)):
        scene.add_cylinder(
            f"{root}/coil_{side}", 0.012, 0.03, COPPER, opacity=0.45, wxyz=ALONG_X, position=(x, 0.0, 0.0)
        )
    scene.add_cylinder(f"{root}/moving/plunger", 0.005, 0.05, STEEL, wxyz=ALONG_X)


def _cruciform(scene: viser.SceneApi, root: str) -> None:
    """Cruciform piezo flexure: a fixed frame, the cross and its target at the centre (moving)."""
    for name, size, position in (
        ("frame_top", (0.09, 0.006, 0.006), (0.0, 0.042, 0.0)),
        ("frame_bottom", (0.09, 0.006, 0.006), (0.0, -0.042, 0.0)),
        ("frame_left", (0.006, 0.09, 0.006), (-0.042, 0.0, 0.0)),
        ("frame_right", (0.006, 0.09, 0.006), (0.042, 0.0, 0.0)),
    ):
        scene.add_box(f"{root}/{name}", FRAME, size, position=position)
    scene.add_box(f"{root}/moving/arm_x", STEEL, (0.06, 0.004, 0.003))
    scene.add_box(f"{root}/moving/arm_y", STEEL, (0.004, 0.078, 0.003))
    scene.add_box(f"{root}/moving/target", TARGET, (0.014, 0.014, 0.008))


def _carriage(scene: viser.SceneApi, root: str) -> None:
    """Any other plant: a carriage (moving) on a rail."""
    scene.add_box(f"{root}/rail", FRAME, (0.1, 0.01, 0.004), position=(0.0, 0.0, -0.007))
    scene.add_box(f"{root}/moving/carriage", STEEL, (0.02, 0.02, 0.01))


DRAWINGS: dict[str, Callable[[viser.SceneApi, str], None]] = {
    "dual_solenoid": _solenoid,
    "piezo_cruciform": _cruciform,
}


@dataclass
class Stage:
    """One rig in the scene: its exaggeration and the measured position (m) it shows."""

    rig: str
    title: str
    model: str
    exaggeration: float
    unit: str
    node: Any = None
    """The viser frame of the moving part (None until the scene runs)."""
    drawn: float | None = None

    def text(self) -> str:
        """One Markdown line: the rig, the position it shows, the factor."""
        scale, label = UNITS[self.unit]
        shown = "–" if self.drawn is None else f"{self.drawn * scale:+.3f} {label}"
        return f"**{self.rig}**: x = {shown} (drawn ×{self.exaggeration:g})"


class StageScene:
    """The viser server and the scene of the rigs; :meth:`start` and :meth:`stop` with the app."""

    def __init__(self, rigs: Iterable[LiveRig], port: int = 0) -> None:
        self._rigs = list(rigs)
        self._requested_port = port
        self.stages: dict[str, Stage] = {}
        """The stages drawn, by rig id (from :meth:`start`, when the rigs know their plants)."""
        self._latest: dict[str, float] = {}
        self._server: viser.ViserServer | None = None
        self._text: Any = None
        self._unsubscribe: list[Callable[[], None]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.secret = secrets.token_urlsafe(32)
        """What the proxy sends in :data:`PROXY_HEADER`; a direct connection to viser does not know it."""

    @property
    def port(self) -> int | None:
        """The loopback port viser really listens on (None while stopped)."""
        return None if self._server is None else self._server.get_port()

    def start(self) -> None:
        """Start viser on loopback, draw the stages, follow the rigs (once they have started)."""
        self.stages = {
            r.id: Stage(
                r.id,
                r.config.title,
                r.plant.name,
                exaggeration(r.config.travel),
                r.config.display_unit,
            )
            for r in self._rigs
        }
        server = viser.ViserServer(host=HOST, port=self._requested_port, label="stagelab", verbose=False)
        self._server = server
        # no public share tunnel, not even if a local page that reaches the port directly asks for one
        server._websock_server.unregister_handler(viser_messages.ShareUrlRequest)
        sockets = server._websock_server
        sockets.on_client_connect(self._admit)  # before viser sends the new client anything
        loop = sockets._background_event_loop
        assert loop is not None  # viser's server runs once constructed
        for connection in list(sockets._live_connections.values()):  # any that came before that
            asyncio.run_coroutine_threadsafe(self._refuse_foreign(connection), loop)
        server.gui.configure_theme(show_share_button=False, show_logo=False)
        centre = -SPACING * (len(self.stages) - 1) / 2
        server.initial_camera.position = (0.04, centre - 0.19, 0.13)
        server.initial_camera.look_at = (0.0, centre, -0.01)
        for i, stage in enumerate(self.stages.values()):
            root = f"/{stage.rig}"
            server.scene.add_frame(root, show_axes=False, position=(0.0, -SPACING * i, 0.0))
            stage.node = server.scene.add_frame(f"{root}/moving", show_axes=False)
            DRAWINGS.get(stage.model, _carriage)(server.scene, root)
            server.scene.add_label(
                f"{root}/label",
                f"{stage.title or stage.rig}: displacement drawn ×{stage.exaggeration:g}",
                position=(-0.045, 0.0, 0.035),
            )
        self._text = server.gui.add_markdown(self._markdown())
        self._stop.clear()
        self._unsubscribe = [rig.subscribe(self._on_block) for rig in self._rigs]
        self._thread = threading.Thread(target=self._run, name="scene", daemon=True)
        self._thread.start()

    async def _admit(self, client: WebsockClientConnection) -> None:
        """viser's callback for a new WebSocket, in its event loop: the proxy's stays, others are closed."""
        server = self._server
        connection = (
            None if server is None else server._websock_server._live_connections.get(client.client_id)
        )
        if connection is not None:
            await self._refuse_foreign(connection)

    async def _refuse_foreign(self, connection: ServerConnection) -> None:
        """Close ``connection`` (1008) unless its handshake carries the secret."""
        presented = connection.request.headers.get(PROXY_HEADER, "") if connection.request else ""
        if not hmac.compare_digest(presented.encode(), self.secret.encode()):
            await connection.close(1008, "connect through the stagelab service's /scene/")

    def stop(self) -> None:
        """Stop following the rigs and stop viser."""
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self._server is not None:
            self._server.stop()
            self._server = None

    def _on_block(self, block: BlockData) -> None:
        """The rigs' callback, in their publishing threads: keep the block's newest measured position (m)."""
        if block.data.shape[0]:  # a target rig may publish a block of events only
            self._latest[block.rig] = float(block.data[-1, 0])

    def _run(self) -> None:
        server = self._server
        assert server is not None
        frame = 0
        while not self._stop.wait(1.0 / FRAME_RATE):
            with server.atomic():
                for stage in self.stages.values():
                    position = self._latest.get(stage.rig)
                    if position is not None and position != stage.drawn:
                        stage.node.position = (stage.exaggeration * position, 0.0, 0.0)
                        stage.drawn = position
            if frame % TEXT_EVERY == 0:
                self._text.content = self._markdown()
            frame += 1

    def _markdown(self) -> str:
        lines = [stage.text() for stage in self.stages.values()]
        return "  \n".join([*lines, "Read-only view; displacements exaggerated as shown."])

    def status(self) -> dict[str, dict[str, Any]]:
        """Per rig: the exaggeration, the axis, the measured position drawn (m) and where (scene m)."""
        return {
            stage.rig: {
                "exaggeration": stage.exaggeration,
                "axis": "x",
                "position": stage.drawn,
                "scene_x": None
                if stage.node is None or stage.drawn is None
                else float(stage.node.position[0]),
            }
            for stage in self.stages.values()
        }
