"""Spectra of recorded signals: the Welch power spectral density of any channel of a stored capture,
experiment run or identification recording (e.g. the error at rest before a step)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query
from pydantic import BaseModel, Field

from backend.api.deps import RecordId, StoreDep, not_found
from backend.auth import Reader
from backend.records.store import Store, Trace
from simulation.identify.estimate import psd

router = APIRouter(prefix="/api", tags=["records"])

Part = Literal["all", "before", "after"]
MIN_SAMPLES = 16
"""Fewest samples a spectrum is estimated from."""


class Spectrum(BaseModel):
    """A one-sided power spectral density (Hann-windowed Welch averages)."""

    source: str = Field(description="capture, run or identification")
    id: int
    channel: str
    channels: list[str] = Field(description="Every channel of the record, for the next choice")
    part: Part = Field(description="The samples used: all, before the trigger or from it on")
    unit: str = Field(description="Unit of the density: the channel's unit squared per Hz")
    frequencies: list[float] = Field(description="Hz, from 0 to the Nyquist frequency")
    psd: list[float]
    rms: float = Field(description="RMS of the samples about their mean, the channel's unit")
    resolution: float = Field(description="Frequency spacing, Hz")
    samples: int


def _refused(field: str, message: str) -> HTTPException:
    """A 422 naming a query parameter, in FastAPI's own error shape."""
    return HTTPException(422, [{"loc": ["query", field], "msg": message, "type": "value_error"}])


def _spectrum(trace: Trace, channel: str, part: Part, resolution: float | None) -> Spectrum:
    if channel not in trace.channels:
        raise _refused("channel", f"no channel {channel!r}; the record has {', '.join(trace.channels)}")
    k = trace.channels.index(channel)
    at = min(max(trace.trigger - trace.start, 0), trace.data.shape[0])
    values = {"all": trace.data[:, k], "before": trace.data[:at, k], "after": trace.data[at:, k]}[part]
    if values.size < MIN_SAMPLES:
        raise _refused("part", f"{values.size} samples {part}: a spectrum needs at least {MIN_SAMPLES}")
    f, density = psd(values - values.mean(), trace.sample_rate, resolution)
    return Spectrum(
        source=trace.kind,
        id=trace.id,
        channel=channel,
        channels=list(trace.channels),
        part=part,
        unit=f"{trace.units[k]}^2/Hz",
        frequencies=f.tolist(),
        psd=density.tolist(),
        rms=float(np.std(values)),
        resolution=float(f[1] - f[0]) if f.size > 1 else trace.sample_rate,
        samples=int(values.size),
    )


Resolution = Annotated[
    float | None, Query(gt=0, le=1e6, description="Frequency resolution to aim for, Hz (default: 8 averages)")
]


def _route(kind: str, load: Callable[[Store, int], Trace | None], default: str) -> None:
    """A route ``GET /api/{kind}s/{record_id}/psd`` over the traces ``load`` reads."""
    description = (
        f"The power spectral density of one channel of a {kind}'s samples (default {default}): all of "
        "them, those before the trigger (at rest before a step) or those from it on."
    )

    @router.get(f"/{kind}s/{{record_id}}/psd", name=f"{kind}_psd", description=description)
    def spectrum(
        record_id: RecordId,
        store: StoreDep,
        who: Reader,
        channel: Annotated[str, Query(max_length=64, description="Channel name")] = default,
        part: Part = "all",
        resolution: Resolution = None,
    ) -> Spectrum:
        trace = load(store, record_id)
        if trace is None:
            raise not_found(f"no {kind} {record_id} with samples")
        return _spectrum(trace, channel, part, resolution)


_route("capture", lambda store, i: store.capture_trace(i), "error")
_route("run", lambda store, i: store.run_trace(i), "error")
_route("identification", lambda store, i: store.identification_trace(i), "position")
