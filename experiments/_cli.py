"""Shared command-line plumbing: one clear error line, exit codes, config printing, the
argparse types that check a value (the training options are declared in
experiments/options.py)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from qrl.errors import ConfigError
from qrl.train.control import Diverged, Interrupted
from qrl.train.disk import DISK_ERRORS, disk_error

EXIT_BAD_INPUT = 2


def fail(message: str) -> None:
    """Print one line on stderr and exit 2."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(EXIT_BAD_INPUT)


def guarded(main: Callable[[], int | None]) -> None:
    """Run `main`, turning bad input (ConfigError) and a full disk or unwritable path into
    one line and exit 2, a stop or a divergence into one line and its exit status; any other
    error keeps its traceback."""
    try:
        code = main()
    except ConfigError as err:
        fail(str(err).splitlines()[0] if str(err) else type(err).__name__)
    except Interrupted as err:
        print(f"interrupted: {err}", file=sys.stderr)
        raise SystemExit(130) from None
    except BrokenPipeError:  # the reader left (`... | head`): stop quietly, as a shell tool
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(141) from None
    except KeyboardInterrupt:
        print("interrupted: stopped at once (Ctrl-C); the checkpoints already written are "
              "intact (each is checked on --resume): continue with --resume", file=sys.stderr)
        raise SystemExit(130) from None
    except Diverged as err:
        print(f"diverged: {err}", file=sys.stderr)
        raise SystemExit(1) from None
    except Exception as err:
        found = disk_error(err)
        if found is None:
            raise
        where = found.filename or "a file"
        advice = getattr(found, "advice", "then continue with --resume (the checkpoints "
                                          "already written are intact)")
        fail(f"cannot write {where}: {DISK_ERRORS[found.errno]}, {advice}")
    raise SystemExit(code or 0)


def print_config(config) -> None:
    """The run's whole config, one JSON line on stderr."""
    print("config: " + json.dumps(config.to_dict()), file=sys.stderr)


def start_run(config, out, resume: bool, note: str = "", from_step: int | None = None) -> dict:
    """Check and build everything first (refusals are one line and nothing is written or
    printed before them), then print `note` and the config and run; results.json's content."""
    from qrl.models.qnetwork import resolve_model
    from qrl.train.preflight import preflight
    from qrl.train.runner import check_out, run

    def announce() -> None:
        if note:
            print(note, file=sys.stderr)
        print_config(config)

    if from_step is not None and not resume:
        raise ConfigError("--from-step goes with --resume R (it picks R's checkpoint)")
    check_out(Path(out), resume)
    config = dataclasses.replace(config, model=resolve_model(config.model))
    preflight(config)
    extra = {} if from_step is None else {"from_step": from_step}
    return run(config, out, resume=resume, checked=True, announce=announce, **extra)


def train_or_resume(p: argparse.ArgumentParser, argv: Sequence[str] | None,
                    new_run: Callable[[argparse.Namespace], tuple[Any, Path, str]],
                    args: argparse.Namespace | None = None) -> Path:
    """A training CLI's main: `--resume R` continues R as saved in its config.json (any flag
    but --resume and --from-step refused), else `new_run(args)` gives (config, run folder,
    note); results.json's content printed as one JSON line. The run folder."""
    from qrl.train.config import RunConfig

    args = p.parse_args(argv) if args is None else args
    if args.resume:
        refuse_changes_on_resume(p, argv, allowed=("--resume", "--from-step"))
        config, out, note = RunConfig.load(args.resume), args.resume, ""
    else:
        config, out, note = new_run(args)
    print(json.dumps(start_run(config, out, resume=bool(args.resume), note=note,
                               from_step=args.from_step)))
    return Path(out)


def _number(text: str, kind: type, what: str, ok: Callable[[float], bool]):
    """argparse type helper: `text` as `kind` (underscores allowed) if `ok`, else one line."""
    try:
        value = kind(text.replace("_", "")) if kind is int else kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not (math.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


NAME_MAX = 255    # bytes in one file name (Linux, macOS)
PATH_MAX = 4096   # bytes in a whole path, its terminating NUL included


def path_arg(text: str) -> Path:
    """argparse type of every path flag: not empty (that is the current folder), valid
    UTF-8 (a record names it), names of at most NAME_MAX bytes, a path below PATH_MAX."""
    if not text:
        raise argparse.ArgumentTypeError("an empty path (it would be the current folder); "
                                         "name a folder")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise argparse.ArgumentTypeError(f"{text!r} is not valid UTF-8; use a UTF-8 name"
                                         ) from None
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"{text!r} holds a NUL byte")
    longest = max((len(part.encode()) for part in Path(text).parts), default=0)
    if longest > NAME_MAX:
        raise argparse.ArgumentTypeError(f"a name in {text[:40]!r}... is {longest} bytes; a "
                                         f"file name holds at most {NAME_MAX}")
    size = len(os.path.abspath(text).encode())
    if size >= PATH_MAX:
        raise argparse.ArgumentTypeError(f"{text[:40]!r}... is {size} bytes as a full path; "
                                         f"a path holds at most {PATH_MAX - 1}")
    return Path(text)


def positive(text: str) -> int:
    """argparse type: an integer >= 1 (underscores allowed)."""
    return _number(text, int, "an integer >= 1", lambda v: v >= 1)


def nonnegative(text: str) -> int:
    """argparse type: an integer >= 0 (underscores allowed)."""
    return _number(text, int, "an integer >= 0", lambda v: v >= 0)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _number(text, float, "a finite number > 0", lambda v: v > 0)


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return _number(text, float, "a finite number >= 0", lambda v: v >= 0)


def probability(text: str) -> float:
    """argparse type: a number in [0, 1]."""
    return _number(text, float, "a probability in [0, 1]", lambda v: 0 <= v <= 1)


def description(doc: str | None) -> str:
    """--help's description: the module's whole docstring (never cut mid-sentence)."""
    return (doc or "").strip()


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """--help with every default shown (not None or an off switch's False) and the
    description's line breaks kept."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)

    def _expand_help(self, action: argparse.Action) -> str:
        """A one-value list default (`--lr`'s, which takes several values) shows as the value."""
        default = action.default
        if isinstance(default, list) and len(default) == 1:
            action = argparse.Action(action.option_strings, action.dest, default=default[0],
                                     help=action.help, choices=action.choices,
                                     metavar=action.metavar, nargs=action.nargs)
        return super()._expand_help(action)


RESUME_NOTE = ("--resume R continues the run saved in R/config.json; flags that would change "
               "it are refused (edit R/config.json instead: the edit is applied and recorded)")


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) instead of usage dumps, defaults in --help."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs):  # type: ignore[override]
        """A flag without help text still shows its default in --help; a `Path` or `str`
        path flag (`--out`, `--resume`, a folder argument) is checked by `path_arg`."""
        if kwargs.get("type") is Path:
            kwargs["type"] = path_arg
        if kwargs.get("help") is None and kwargs.get("default") not in (None, False):
            kwargs["help"] = "(default: %(default)s)"
        return super().add_argument(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        fail(f"{message} (see {self.prog} --help)")


def given_flags(p: argparse.ArgumentParser, argv: Sequence[str] | None) -> list[str]:
    """The option strings the command line `argv` gave (None: sys.argv[1:])."""
    argv = sys.argv[1:] if argv is None else list(argv)
    options = {s: a for a in p._actions for s in a.option_strings}
    given = []
    for word in argv:
        name = word.split("=", 1)[0]
        matches = [s for s in options if s == name] or [s for s in options
                                                          if s.startswith(name)]
        if word.startswith("--") and len(matches) == 1:
            flag = options[matches[0]].option_strings[-1]
            if flag not in given:
                given.append(flag)
    return given


def refuse_changes_on_resume(p: argparse.ArgumentParser, argv: Sequence[str] | None,
                             allowed: Sequence[str] = ("--resume",)) -> None:
    """With --resume, any flag but `allowed` would change the run: one line, exit 2."""
    extra = [f for f in given_flags(p, argv) if f not in allowed]
    if extra:
        raise ConfigError(f"--resume continues the run as saved in its config.json; "
                          f"{', '.join(extra)} would change it and are refused (drop them, "
                          "or edit config.json)")
