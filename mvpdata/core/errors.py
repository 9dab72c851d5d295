"""The error a stage raises when it cannot start or finish (its output refused, locked, damaged,
an input unfinished): every command prints its message as one line and exits 1."""

from __future__ import annotations


class StageError(RuntimeError):
    """A stage that cannot start or finish; the message says why and what to do."""
