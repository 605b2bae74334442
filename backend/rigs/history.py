"""A rig's controller history: what an undo returns to and a redo re-applies."""

from __future__ import annotations

import collections
from typing import Any, Literal

HISTORY_KEPT = 50
"""Controller changes an undo can go back (the oldest goes first)."""

Direction = Literal["undo", "redo"]


class ParamHistory:
    """Two stacks of controllers (``{"name", "params"}``): a change pushes the one it replaced onto the
    undo stack and empties the redo stack; an undo moves the present controller onto the redo stack, a
    redo back. The rig's loop thread changes it, with the controller, in one command."""

    def __init__(self) -> None:
        self._stacks: dict[Direction, collections.deque[dict[str, Any]]] = {
            "undo": collections.deque(maxlen=HISTORY_KEPT),
            "redo": collections.deque(maxlen=HISTORY_KEPT),
        }

    def changed(self, replaced: dict[str, Any]) -> None:
        """A new controller replaced ``replaced``."""
        self._stacks["undo"].append(replaced)
        self._stacks["redo"].clear()

    def peek(self, direction: Direction) -> dict[str, Any] | None:
        """The controller an undo (redo) would apply, None when there is none."""
        stack = self._stacks[direction]
        return stack[-1] if stack else None

    def moved(self, direction: Direction, present: dict[str, Any]) -> None:
        """An undo (redo) applied the top of its stack and replaced ``present``."""
        self._stacks[direction].pop()
        self._stacks["redo" if direction == "undo" else "undo"].append(present)

    def counts(self) -> dict[str, int]:
        """How many changes can be undone and redone."""
        return {name: len(stack) for name, stack in self._stacks.items()}
