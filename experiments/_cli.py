"""Shared command-line plumbing: one clear error line, exit codes, config printing."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

from qrl.train.control import Diverged, Interrupted

EXIT_BAD_INPUT = 2


def fail(message: str) -> None:
    """Print one line on stderr and exit 2."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(EXIT_BAD_INPUT)


def guarded(main: Callable[[], int | None]) -> None:
    """Run `main`, turning known failures into one line and an exit status."""
    try:
        code = main()
    except ValueError as err:
        fail(str(err).splitlines()[0] if str(err) else type(err).__name__)
    except Interrupted as err:
        print(f"interrupted: {err}; the checkpoint is saved, continue with --resume",
              file=sys.stderr)
        raise SystemExit(130) from None
    except Diverged as err:
        print(f"diverged: {err}; the last good checkpoint is kept (resume with --resume, "
              "e.g. after lowering the learning rate in config.json)", file=sys.stderr)
        raise SystemExit(1) from None
    raise SystemExit(code or 0)


def print_config(config) -> None:
    """The run's whole config, one JSON line on stderr."""
    print("config: " + json.dumps(config.to_dict()), file=sys.stderr)


def positive(text: str) -> int:
    """argparse type: an integer >= 1 (underscores allowed)."""
    try:
        value = int(text.replace("_", ""))
    except ValueError:
        raise ValueError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise ValueError(f"expected a positive integer, got {text!r}")
    return value


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) instead of usage dumps."""

    def error(self, message: str) -> None:  # type: ignore[override]
        fail(f"{message} (see {self.prog} --help)")
