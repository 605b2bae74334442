"""Replay route: a stored capture or experiment run re-executed in simulation beside the measurement."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool

from backend.api.deps import RigsDep, StoreDep, refused
from backend.auth import Operator
from backend.replay import ReplayOut, ReplayRequest, replay
from backend.rigs.commands import CommandError

router = APIRouter(prefix="/api", tags=["records"])


@router.post("/replays")
async def replay_record(request: ReplayRequest, store: StoreDep, rigs: RigsDep, who: Operator) -> ReplayOut:
    """Re-run a stored capture's or run's step in simulation with the controller that ran it, on the
    rig's model (``plant_params`` laid over it: an identified model's, say), and answer both traces from
    the step on (s, m), the model error (measured minus simulated, m) and both traces' step metrics. No rig
    moves; like a simulation, it takes the operator token (it costs CPU time). 422 names a bad field."""
    try:
        return await run_in_threadpool(replay, store, rigs, request)
    except CommandError as e:
        raise refused(e) from None
