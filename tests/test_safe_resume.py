"""A run folder is data: resuming one never unpickles (bug 6), and bad input is one line."""

import base64
import json
import pickle
import subprocess
import sys

import numpy as np
import pytest

from qrl.errors import ConfigError
from qrl.train.checkpoint import write_manifest


class Boom:
    """Unpickling this writes a marker file: proof that code ran."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def payload(path) -> str:
    return base64.b64encode(pickle.dumps(Boom(str(path)))).decode("ascii")


def test_gymnasium_env_state_never_unpickles(tmp_path):
    from qrl.envs.gymnasium_cartpole import make_cartpole

    env = make_cartpole(2, seed=0)
    env.reset()
    state = env.get_state()
    assert json.loads(json.dumps(state)) == state  # plain JSON
    state["envs"][0]["rng"] = payload(tmp_path / "pwned")
    with pytest.raises(ValueError):
        env.set_state(state)
    assert not (tmp_path / "pwned").exists()


def test_atari_env_state_is_bytes_and_json_and_never_unpickles(tmp_path):
    from qrl.envs.atari_python import AtariPyEnv

    env = AtariPyEnv("breakout", 2, seed=1)
    env.reset()
    for _ in range(5):
        env.step(np.ones(2, np.int32))
    state = json.loads(json.dumps(env.get_state()))
    ahead = [env.step(np.ones(2, np.int32)).obs for _ in range(3)]
    env.set_state(state)
    again = [env.step(np.ones(2, np.int32)).obs for _ in range(3)]
    np.testing.assert_array_equal(ahead, again)
    for field in ("rngs", "stack"):
        bad = json.loads(json.dumps(state))
        bad[field] = [payload(tmp_path / "pwned")] * 2 if field == "rngs" else payload(
            tmp_path / "pwned")
        with pytest.raises(ValueError):
            env.set_state(bad)
    assert not (tmp_path / "pwned").exists()
    env.close()


def test_resuming_a_planted_run_folder_runs_no_code(tmp_path):
    """An old-format (pickled) or planted env state in a checkpoint is not loaded: the run
    warns, restarts its games and finishes."""
    sys.path.insert(0, "tests")
    from test_loops import config

    from qrl.train.control import Interrupted
    from qrl.train.runner import run

    cfg = config("gymnasium", total_frames=200, chunk_steps=50)
    out = tmp_path / "r"
    with pytest.raises(Interrupted):
        run(cfg, out, stop_after_steps=100)
    meta_file = next((out / "checkpoints").glob("100/meta/*"))
    meta = json.loads(meta_file.read_text())
    assert "env_state" in meta
    for env in meta["env_state"]["envs"]:
        env["rng"] = payload(tmp_path / "pwned")
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match="checkpoint 100 .*does not match its checksum"):
        run(cfg, out, resume=True)
    write_manifest(out / "checkpoints" / "100")  # checksums catch damage, not a forger
    results = run(cfg, out, resume=True)
    assert results["finished"] and not (tmp_path / "pwned").exists()


def cli(*args):
    return subprocess.run([sys.executable, "-c", *args], capture_output=True, text=True,
                          timeout=600)


def test_only_config_errors_become_one_line_and_exit_2():
    bad = cli("from experiments._cli import guarded\nfrom qrl.errors import ConfigError\n"
              "def main():\n    raise ConfigError('bad --thing\\nmore')\nguarded(main)")
    assert bad.returncode == 2 and bad.stderr.strip() == "error: bad --thing"
    internal = cli("from experiments._cli import guarded\n"
                   "def main():\n    raise ValueError('internal')\nguarded(main)")
    assert internal.returncode == 1 and "Traceback" in internal.stderr


def test_choices_are_written_once():
    from experiments.atari import parser as atari_parser
    from experiments.cartpole import parser as cartpole_parser
    from qrl.agents.config import CHOICES
    from qrl.quantum import DIFF_METHODS
    from qrl.quantum.circuit.architectures import ARCHITECTURES, SYMBOL_ORDERS

    def choices(p, flag):
        return tuple(next(a for a in p._actions if flag in a.option_strings).choices)

    a, c = atari_parser(), cartpole_parser()
    assert choices(a, "--diff") == choices(c, "--diff") == tuple(DIFF_METHODS)
    assert choices(a, "--arch") == choices(c, "--arch") == tuple(ARCHITECTURES)
    assert choices(a, "--symbol-order") == tuple(SYMBOL_ORDERS)
    assert choices(c, "--loss") == tuple(CHOICES["loss"])
    with pytest.raises(ConfigError):
        from qrl.agents.config import DDQNConfig

        DDQNConfig(loss="l1")
