"""The stream's JSON messages (docs/stream.md), one model each: server to client ``hello``, ``event`` (one
model per event kind) and ``reply``; client to server ``command`` and ``config``.

:mod:`backend.stream` sends what these describe; the loop's own events are built as dicts in the rig's
threads and go out without being validated again (the stream is the hot path), and the stream tests
validate every message they receive against :data:`ServerMessage`. The models join the OpenAPI schema's
components (:func:`openapi_components`), so the panel's TypeScript types for them are generated with
the REST types. SI units throughout."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter
from pydantic.json_schema import GenerateJsonSchema, JsonSchemaValue
from pydantic_core import core_schema

from backend.api.experiments import CurrentRun
from backend.rigs.schema import (
    ArmRecord,
    CaptureSummary,
    CommandRecord,
    ControllerRecord,
    HistoryCounts,
    SafeRecord,
    SetpointRecord,
    TriggerRecord,
    Trip,
)


class Message(BaseModel):
    """A stream message: no key beyond its fields."""

    model_config = ConfigDict(extra="forbid")


# ---- server to client -----------------------------------------------------------------------------


class Hello(Message):
    """The first message of a stream: what its frames hold."""

    type: Literal["hello"]
    rig: str
    title: str
    format: Literal["SLF1"] = Field(description="The binary frames' format")
    version: int = Field(description="The frame format's version")
    header_size: int = Field(description="Bytes of a frame's header")
    channels: list[str] = Field(description="The frames' columns, in order")
    units: dict[str, str] = Field(description="Every channel's SI unit")
    sample_rate: float = Field(description="The rig's full sample rate, Hz")
    decimation: int = Field(description="Samples per frame row")
    block_samples: int = Field(description="Samples of one loop block")
    queue_frames: int = Field(description="Frames this client's queue holds before it drops the oldest")
    operator: bool = Field(description="Whether this stream may send commands")


class Event(Message):
    """A rig event, sent with the block it happened in."""

    type: Literal["event"]
    rig: str


class CommandEvent(CommandRecord):
    """An accepted command, as audited: the fields of its REST answer."""

    type: Literal["event"]
    rig: str
    event: Literal["command"]
    forced: bool | None = Field(None, description="A controller change's or an arm's")
    history: HistoryCounts | None = Field(None, description="A controller change's")
    start: int | None = Field(None, description="An excitation's first sample")


class TripEvent(Trip):
    """A latched trip."""

    type: Literal["event"]
    rig: str
    event: Literal["trip"]


class StateEvent(Event):
    """The rig armed, disarmed, or its loop answering again after a silence."""

    event: Literal["armed", "disarmed", "loop_answering"]
    sample: int


class CaptureEvent(CaptureSummary):
    """A capture is ready: its summary (``GET /api/rigs/{rig}/captures/{id}`` has its samples)."""

    type: Literal["event"]
    event: Literal["capture"]
    sample: int = Field(description="Sample at which it was announced")


class ControllerEvent(Event):
    """A controller switched in, or the active one retuned."""

    event: Literal["controller_switched", "parameters_changed"]
    sample: int
    name: str
    params: dict[str, Any]


class FaultEvent(Event):
    """A fault injected into a simulated rig."""

    event: Literal["fault"]
    sample: int
    kind: str
    duration: float = Field(description="s")


class FaultClearedEvent(Event):
    """An injected fault's time is over."""

    event: Literal["fault_cleared"]
    sample: int
    kind: str


class DisturbanceEvent(Event):
    """A simulated plant's parameters or sensor noise changed."""

    event: Literal["disturbance"]
    sample: int
    changes: dict[str, Any]


class ExcitationEvent(Event):
    """An identification's excitation started or finished playing."""

    event: Literal["excitation_started", "excitation_finished"]
    sample: int
    start: int = Field(description="Its first sample")
    played: int
    total: int
    outcome: str | None = Field(description="completed, stopped, tripped or disarmed (null: playing)")
    reason: str | None
    injection: str


class CommandOutcomeEvent(Event):
    """What became of a command answered ``pending`` (its id) or cancelled."""

    event: Literal["command_outcome"]
    id: int
    command: str
    status: str


class ExperimentProgressEvent(Event):
    """An experiment's progress."""

    event: Literal["experiment_progress"]
    experiment: int
    fraction: float
    completed_runs: int
    total_runs: int
    current: CurrentRun | None
    cancelling: bool


class JobFinishedEvent(Event):
    """An experiment or an identification ended."""

    event: Literal["experiment_finished", "identification_finished"]
    experiment: int | None = None
    identification: int | None = None
    status: str
    message: str | None


class RestoreFailedEvent(Event):
    """An experiment could not give the rig its controller back."""

    event: Literal["experiment_restore_failed"]
    experiment: int
    controller: str
    reason: str


class IdentificationProgressEvent(Event):
    """An identification's progress."""

    event: Literal["identification_progress"]
    identification: int
    fraction: float
    played: int
    total: int
    phase: str
    cancelling: bool


AnyEvent = Annotated[
    CommandEvent
    | TripEvent
    | StateEvent
    | CaptureEvent
    | ControllerEvent
    | FaultEvent
    | FaultClearedEvent
    | DisturbanceEvent
    | ExcitationEvent
    | CommandOutcomeEvent
    | ExperimentProgressEvent
    | JobFinishedEvent
    | RestoreFailedEvent
    | IdentificationProgressEvent,
    Field(discriminator="event"),
]


class ConfigResult(Message):
    """A ``config`` message's answer: the stream's decimation from the next block."""

    decimation: int
    sample_rate: float = Field(description="Hz")


class ReplyOk(Message):
    """A message carried out: a command's record (as its REST answer) or a config's result."""

    type: Literal["reply"]
    id: Any = Field(description="The request's id, as sent")
    ok: Literal[True]
    result: SetpointRecord | TriggerRecord | ControllerRecord | ArmRecord | SafeRecord | ConfigResult


class ReplyError(Message):
    """A refused message: ``field`` names the offending input; a job's refusal names the job, a command
    the loop did not carry out its id and status."""

    field: str
    message: str
    experiment: int | None = None
    identification: int | None = None
    command: int | None = None
    status: Literal["cancelled", "pending"] | None = None


class ReplyRefused(Message):
    """A refused message."""

    type: Literal["reply"]
    id: Any = Field(description="The request's id, as sent (null: the message had none, or no JSON)")
    ok: Literal[False]
    error: ReplyError


StreamMessage = Annotated[Hello | AnyEvent | ReplyOk | ReplyRefused, Field(description="A stream message")]
"""Every JSON message a stream sends (its binary frames are SLF1, docs/stream.md)."""

SERVER_MESSAGES: TypeAdapter[Any] = TypeAdapter(StreamMessage)


class _Sent(GenerateJsonSchema):
    """JSON Schema of what is sent, as FastAPI writes its answers': a field's default is not stated (a
    default marks a field as always present to openapi-typescript; these may be left out)."""

    def default_schema(self, schema: core_schema.WithDefaultSchema) -> JsonSchemaValue:
        return self.generate_inner(schema["schema"])


def openapi_components(ref: str = "#/components/schemas/{model}") -> dict[str, Any]:
    """JSON Schemas of the stream's messages, by name, ``StreamMessage`` their union: for the OpenAPI
    schema's components (no route answers them; the panel's types are generated from there)."""
    schema = SERVER_MESSAGES.json_schema(mode="serialization", ref_template=ref, schema_generator=_Sent)
    found: dict[str, Any] = schema.pop("$defs")
    found["StreamMessage"] = schema
    return found
