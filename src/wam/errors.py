"""Errors that wam reports to a user: each names the file (or topic, or sample) and the problem."""

from __future__ import annotations

__all__ = ["InputError", "StoreError", "WamError"]


class WamError(Exception):
    """Base class of every error wam reports to a user as one clear line (the CLI prints it, no trace)."""


class InputError(WamError, ValueError):
    """Bad input: a corrupt file, NaN heights, a wrong shape, a missing topic. Names the source."""


class StoreError(WamError):
    """A sample store that cannot be opened, written or resumed. Names the store path."""
