"""One argparse parser for every benchmark: the whole docstring as description, defaults shown."""

from __future__ import annotations

import argparse


class DefaultsHelp(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Keeps the docstring's line breaks; options with help text get their default appended."""


class _Parser(argparse.ArgumentParser):
    """argparse shows no default for an option without help text: give those one."""

    def add_argument(self, *args, **kwargs):
        if not kwargs.get("help") and kwargs.get("default") not in (None, False):
            kwargs["help"] = "(default: %(default)s)"
        return super().add_argument(*args, **kwargs)


def parser(doc: str | None) -> argparse.ArgumentParser:
    """An ArgumentParser described by a module's docstring, with defaults in --help."""
    return _Parser(description=doc, formatter_class=DefaultsHelp)
