"""The one error a user can fix: bad input (a flag, a config value, a run folder)."""

from __future__ import annotations


class ConfigError(ValueError):
    """Bad user input; the CLIs print its first line and exit 2 (other errors keep their
    traceback)."""
