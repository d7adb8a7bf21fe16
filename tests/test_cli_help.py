"""Every CLI's --help answers at once (exit 0, nothing run, nothing written), shows the
defaults and its module docstring whole (no description cut mid-sentence).

Bugs planted and caught here: the description back to `__doc__.splitlines()[0]` (cut), the
formatter without ArgumentDefaultsHelpFormatter (no defaults), a flag without help text
losing its default.
"""

from __future__ import annotations

import importlib
import os
import sys

import pytest

CLIS = ["atari", "cartpole", "minatar", "gradient_variance", "sweep", "random_play",
        "shots_study", "symbol_order", "atari_probe", "minatar_games"]
DEFAULTS = {"atari": ["--variant VARIANT", "(default: D10Q)", "(default: 10000000)",
                      "(default: paper)"],
            "cartpole": ["(default: D5D)", "(default: 100000)", "(default: 0.001)"],
            "minatar": ["(default: C5Q)", "(default: 100000)", "(default: 60000)"],
            "gradient_variance": ["(default: 200)"],
            "sweep": ["(default: paper)"],
            "random_play": ["(default: breakout)", "(default: 400)"],
            "symbol_order": ["(default: ['cartpole', 'minatar'])"]}
HELP_ARGV = {"symbol_order": ["report", "--help"]}  # its defaults are the commands'
NO_DEFAULTS = {"minatar_games", "shots_study"}  # positional arguments only


def words(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.parametrize("name", CLIS)
def test_help_answers_with_defaults_and_whole_description(name, capsys, monkeypatch,
                                                          tmp_path):
    module = importlib.import_module(f"experiments.{name}")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [f"experiments.{name}", *HELP_ARGV.get(name, ["--help"])])
    with pytest.raises(SystemExit) as exit_:
        module.main()
    out = capsys.readouterr().out
    assert exit_.value.code in (0, None)
    assert os.listdir(tmp_path) == []  # nothing written
    if name not in HELP_ARGV:
        assert words(module.__doc__) in words(out)  # the whole docstring, not its first line
    assert ("(default:" in out) is (name not in NO_DEFAULTS)
    for expected in DEFAULTS.get(name, []):
        assert expected in out, (name, expected)
