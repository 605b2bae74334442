"""How a command travels to a rig's loop: its ticket (id and deadline), its reply, and who may send it.

A command is taken by the loop at most once, and only before its deadline; a caller that stops waiting
cancels what was not taken. So a command answered as failed never takes effect later (a frozen loop
used to carry out, after it resumed, set points its callers had been told had failed). The answer
says which of three it was:

- done: the loop carried it out (the command's record);
- ``cancelled``: the loop did not take it before its deadline, and never will;
- ``pending``: the caller cannot know yet (the loop process does not answer). A command with a
  deadline then either took effect before it or never will; an e-stop has no deadline (stopping late
  is still the safe direction) and takes effect as soon as the loop runs again. The outcome is
  published later as a ``command_outcome`` event with the same id.

While a job (an experiment, an identification) holds a rig (:class:`Exclusive`), only the job's own
commands, e-stop and the statistics reset get through; every other command is refused naming the
job's kind (``experiment``, ``identification``).
"""

from __future__ import annotations

import contextlib
import contextvars
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

COMMAND_TIMEOUT = 5.0
"""s a command may wait for the loop to take it (its deadline) before it is cancelled."""
TAKEN_WAIT = 2.0
"""s a caller still waits for a command the loop has taken (it is being carried out) before it reads
as pending."""
NO_DEADLINE = frozenset({"estop", "latch"})
"""Commands that never expire: stopping late is still the safe direction."""
UNGUARDED = frozenset({"estop", "reset_stats", "latch"})
"""Commands that pass while a job holds the rig (e-stop, the statistics reset, a service latch)."""

Job = tuple[str, int]
"""A job that may hold a rig: its kind (``experiment``, ``identification``) and its id."""


CommandKind = Literal["invalid", "conflict", "unavailable"]
"""Why a command is refused: its input is invalid (HTTP 422), the rig's state refuses a valid input
(409), or the rig cannot take commands now (503)."""


class CommandError(ValueError):
    """A command the rig refuses; ``field`` names the offending input, ``kind`` says why
    (:data:`CommandKind`), ``cause`` names the trip cause that refuses it, if one does. ``details`` go
    into the error as they are (JSON-ready), e.g. the experiment's id or the command's id and status."""

    def __init__(
        self,
        field: str,
        message: str,
        *,
        kind: CommandKind = "invalid",
        cause: str | None = None,
        details: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.detail = message
        self.kind: CommandKind = kind
        self.cause = cause
        self.details = details or {}

    def at(self, field: str) -> CommandError:
        """The same refusal naming ``field`` (its place in a request's body)."""
        return CommandError(field, self.detail, kind=self.kind, cause=self.cause, details=self.details)


def tripped(what: str, trip: dict[str, Any]) -> CommandError:
    """The refusal of ``what`` (e.g. ``"a set point"``) while ``trip`` is latched: a conflict (409)
    naming ``trip`` and its cause."""
    cause = str(trip.get("cause") or "trip")
    return CommandError(
        "trip",
        f"{what} refused: the rig is tripped ({cause}: {trip['reason']}); re-arm it first",
        kind="conflict",
        cause=cause,
    )


def not_taken(command_id: int, status: str, message: str) -> CommandError:
    """The 409 of a command the loop did not carry out: ``status`` 'cancelled' or 'pending'."""
    return CommandError(
        "command", message, kind="conflict", details={"command": command_id, "status": status}
    )


@dataclass(frozen=True)
class Ticket:
    """A command's id and deadline (``time.monotonic`` s, shared by the processes of one machine;
    None: it never expires)."""

    id: int
    deadline: float | None


TICKET: contextvars.ContextVar[Ticket | None] = contextvars.ContextVar("command_ticket", default=None)
"""The ticket of the command being submitted in this context (a loop process sets the service's)."""
ACTING_FOR: contextvars.ContextVar[Job | None] = contextvars.ContextVar("acting_for", default=None)
"""The job on whose behalf this context sends commands."""


class Reply:
    """A queued command's answer, handed from the thread that carries it out to the caller; it is
    taken at most once, before its deadline (see the module docstring)."""

    def __init__(self, ticket: Ticket) -> None:
        self.ticket = ticket
        self._event = threading.Event()
        self._lock = threading.Lock()
        self._state = "queued"
        self._value: Any = None
        self._error: CommandError | None = None

    def take(self) -> bool:
        """The carrier, before it acts: True if it may carry the command out now; False if the caller
        gave up or the deadline passed (the command is then cancelled: the caller learns so)."""
        deadline = self.ticket.deadline
        with self._lock:
            if self._state == "queued" and (deadline is None or time.monotonic() <= deadline):
                self._state = "taken"
                return True
            if self._state == "queued":
                self._state = "cancelled"
            self._event.set()
            return False

    def set(self, value: Any) -> None:
        self._value = value
        self._event.set()

    def fail(self, error: CommandError) -> None:
        self._error = error
        self._event.set()

    def wait(self, timeout: float) -> Any:
        """The value, or the CommandError raised. A command with a deadline is waited for until then
        and cancelled if not taken; one without, ``timeout`` s, after which it reads as pending."""
        deadline = self.ticket.deadline
        limit = timeout if deadline is None else max(0.0, deadline - time.monotonic())
        if not self._event.wait(limit):
            with self._lock:
                if self._state == "queued" and deadline is not None:
                    self._state = "cancelled"
            if self._state == "taken":  # being carried out: it is quick
                self._event.wait(TAKEN_WAIT)
        if self._event.is_set() and self._state != "cancelled":
            if self._error is not None:
                raise self._error
            return self._value
        ident = self.ticket.id
        if self._state == "cancelled":
            raise not_taken(
                ident, "cancelled", f"command {ident} was cancelled: the loop did not take it in time"
            )
        raise not_taken(
            ident,
            "pending",
            f"command {ident} is pending: the loop has not carried it out yet"
            + (" (an e-stop takes effect as soon as it runs)" if deadline is None else ""),
        )


class Exclusive:
    """Which job holds a rig: while one does, other commands are refused naming the job's kind."""

    def __init__(self, rig: str) -> None:
        self.rig = rig
        self.holder: Job | None = None
        self._lock = threading.Lock()

    def hold(self, job: Job) -> None:
        """Hold the rig for ``job`` (CommandError naming the holder's kind if another holds it)."""
        with self._lock:
            if self.holder is not None:
                raise self._refusal()
            self.holder = job

    def release(self, job: Job) -> None:
        """End ``job``'s hold (if it holds the rig)."""
        with self._lock:
            if self.holder == job:
                self.holder = None

    def check(self, command: str) -> None:
        """Refuse ``command`` (a rig method's name) unless it passes (see the class docstring)."""
        holder = self.holder
        if holder is not None and command not in UNGUARDED and ACTING_FOR.get() != holder:
            raise self._refusal()

    def _refusal(self) -> CommandError:
        holder = self.holder
        kind, ident = holder if holder is not None else ("experiment", 0)
        return CommandError(
            kind,
            f"{kind} {ident} is running on rig {self.rig}: only e-stop and cancelling the "
            f"{kind} are allowed until it ends",
            kind="conflict",
            details={kind: ident},
        )


@contextlib.contextmanager
def acting_for(job: Job) -> Iterator[None]:
    """Send this context's commands on behalf of ``job`` (they pass its hold)."""
    token = ACTING_FOR.set(job)
    try:
        yield
    finally:
        ACTING_FOR.reset(token)


@contextlib.contextmanager
def ticketed(ticket: Ticket) -> Iterator[None]:
    """Submit this context's command with ``ticket`` (its id and deadline)."""
    token = TICKET.set(ticket)
    try:
        yield
    finally:
        TICKET.reset(token)
