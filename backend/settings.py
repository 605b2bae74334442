"""Service settings: one pydantic-settings class, read from ``STAGELAB_*`` environment variables."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Where the service listens, what it runs, who may do what."""

    model_config = SettingsConfigDict(env_prefix="STAGELAB_", extra="ignore")

    host: str = Field("127.0.0.1", description="Interface to bind (loopback by default)")
    port: int = Field(8000, ge=0, le=65535, description="HTTP port (0: any free port)")
    config: Path | None = Field(
        None, description="Rig configuration TOML (None: the built-in simulated rigs)"
    )
    data_dir: Path = Field(Path("data"), description="Folder of the SQLite database and the generated token")
    database_url: str | None = Field(None, description="SQLAlchemy URL (default: SQLite in data_dir, WAL)")
    token: str | None = Field(
        None, description="Operator token (default: generated on first start, printed once)"
    )
    anonymous: Literal["read-only", "none"] = Field(
        "read-only", description="What a request without a token may do"
    )
    allowed_origins: list[str] = Field(
        [],
        description="Origins besides the service's own (the Host a request is sent to) whose pages may "
        "write with the session cookie and open WebSockets, e.g. a development server's",
    )
    allowed_hosts: list[str] = Field(
        [],
        description="Host names the service answers to besides loopback names, the bound host and IP "
        "addresses (a request for any other Host gets a 400: DNS rebinding)",
    )
    forwarded_allow_ips: list[str] = Field(
        [],
        description="Addresses of reverse proxies whose X-Forwarded-For and X-Forwarded-Proto are trusted "
        "(stagelab serve --forwarded-allow-ips; default: none, the peer's address is the client's)",
    )
    auth_burst: int = Field(10, gt=0, description="Different wrong tokens a client may present in a row")
    auth_refill: float = Field(
        1.0, gt=0.0, le=3600.0, description="s after which a throttled client may try one more token"
    )
    max_request_bytes: int = Field(1_000_000, gt=0, description="Largest accepted request body, bytes")
    max_json_depth: int = Field(
        32, gt=0, le=500, description="Deepest nesting of arrays and objects in a request body or message"
    )
    max_ws_message_bytes: int = Field(65_536, gt=0, description="Largest accepted WebSocket message, bytes")
    client_queue_frames: int = Field(
        256, gt=0, description="Frames buffered per stream client before dropping"
    )
    stream_send_buffer: int = Field(
        32_768, ge=4096, description="Kernel send buffer of each client socket, bytes"
    )
    loop_priority: int = Field(
        10,
        ge=0,
        le=99,
        description="Real-time (SCHED_FIFO) priority of the rigs' loop threads where the process may set "
        "one (root or CAP_SYS_NICE); 0: the normal scheduler",
    )
    loop_process: bool = Field(
        True,
        description="Run each rig's loop in a process of its own (false: a thread of the service's process, "
        "sharing its interpreter lock with the event loop and the request handlers)",
    )
    loop_watchdog_blocks: int = Field(
        100,
        ge=0,
        le=100_000,
        description="Block periods without a block from a rig's loop process after which the service trips "
        "the rig (cause loop_stalled, latched until an explicit arm); 0: no watchdog",
    )
    anonymous_read_rate: float = Field(
        100.0,
        gt=0.0,
        description="Requests per second a client address may make without a token (a burst of twice "
        "as many); beyond it, 429 with Retry-After",
    )
    scene: bool = Field(True, description="Serve the 3D view of the stages (a viser server on loopback)")
    scene_port: int = Field(
        0, ge=0, le=65535, description="Loopback port of the 3D view's viser server (0: any free port)"
    )
    dask_scheduler: str | None = Field(
        None,
        pattern=r"^(tcp|tls|inproc|ws|wss)://",
        description="Dask scheduler that sweeps on the dask executor use when their spec names none, e.g. "
        "tcp://dask-scheduler:8786 (None: a LocalCluster started per sweep)",
    )

    @property
    def db_url(self) -> str:
        """The records database URL."""
        return self.database_url or f"sqlite:///{self.data_dir / 'stagelab.db'}"
