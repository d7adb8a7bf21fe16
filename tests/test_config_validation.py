"""config.json: only the fields that apply, what the run resolved under "resolved", a
strict round trip, and every value type- and range-checked when it is loaded (--resume).

Bugs planted and caught here (one at a time): `to_dict` keeping the unused agent fields;
the unused agent fields not reset to their defaults (configs differing only there unequal);
bool accepted as an int; a float accepted for an int field; "resolved" read back as a
config field; `git_commit` not checking `rev-parse`'s status outside a checkout.
"""

from __future__ import annotations

import dataclasses
import json

import pytest

from experiments import atari, cartpole, minatar
from experiments._cli import guarded
from qrl.agents.config import DDQNConfig
from qrl.errors import ConfigError
from qrl.train.config import EnvConfig, RunConfig
from qrl.train.provenance import git_commit

MAKERS = {
    "cartpole": lambda: cartpole.config_from_args(cartpole.parser().parse_args([])),
    "cartpole-lr-end": lambda: cartpole.config_from_args(
        cartpole.parser().parse_args(["--lr-end", "1e-4", "--env", "gymnasium"])),
    "minatar": lambda: minatar.config_from_args(minatar.parser().parse_args([])),
    "atari": lambda: atari.config_from_args(atari.parser().parse_args(["--frames", "20000"])),
    "atari-released": lambda: atari.config_from_args(
        atari.parser().parse_args(["--frames", "20000", "--protocol", "released"])),
}


def config_of(name: str) -> RunConfig:
    """The named CLI's config (Atari ones skip where ale-py is missing)."""
    if name.startswith("atari"):
        pytest.importorskip("ale_py")
    return MAKERS[name]()


@pytest.mark.parametrize("name", ["cartpole", "cartpole-lr-end", "minatar", "atari",
                                  "atari-released"])
def test_round_trip_gives_the_same_config(tmp_path, name):
    config = config_of(name)
    config.save(tmp_path, {"backend": "cpu"})
    assert RunConfig.load(tmp_path) == config
    assert RunConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config


def test_saved_config_holds_only_what_applies():
    cart, cart_lin, atari_paper = (config_of(k).to_dict() for k in ("cartpole",
                                                                     "cartpole-lr-end",
                                                                     "atari"))
    # CartPole: constant lr, linear epsilon, hard copies, no Atari options, no buffer note
    assert {"lr_end", "lr_decay_frames", "epsilon_decay", "tau"}.isdisjoint(cart["agent"])
    assert {"sticky", "clip_reward", "atari_env", "episodic_life", "serve"}.isdisjoint(
        cart["env"])
    assert "buffer_note" not in cart and "seed_axis" not in cart
    assert cart["agent"]["epsilon_duration"] == 10_000
    # --lr-end makes the schedule linear: its end and length apply now
    assert cart_lin["agent"]["lr_end"] == 1e-4 and "lr_decay_frames" in cart_lin["agent"]
    assert cart_lin["seed_axis"] == "auto"  # gymnasium runs on the host loop
    # Atari (paper): multiplicative epsilon, linear lr, all env options
    assert "epsilon_duration" not in atari_paper["agent"] and "tau" not in atari_paper["agent"]
    assert atari_paper["agent"]["lr_end"] == 1e-4
    assert atari_paper["env"]["sticky"] == 0.0 and atari_paper["buffer_note"]
    released = config_of("atari-released").to_dict()["agent"]  # soft+hard copies: tau applies
    assert released["tau"] == 0.001 and "epsilon_decay" not in released


def test_unused_fields_hold_their_defaults():
    """A config that differs only in fields that do not apply is the same config."""
    base = config_of("cartpole")
    odd = dataclasses.replace(base, agent=dataclasses.replace(base.agent, lr_end=0.5, tau=0.3),
                              env=dataclasses.replace(base.env, sticky=0.25, serve=True))
    assert odd == base


def test_resolved_is_recorded_and_ignored_on_load(tmp_path):
    from qrl.train.provenance import resolved

    info = resolved()
    assert {"backend", "device", "jax", "qrl", "commit"} <= set(info)
    import jax

    import qrl
    assert info["jax"] == jax.__version__ and info["qrl"] == qrl.__version__
    assert info["backend"] == jax.default_backend()
    config = config_of("cartpole")
    config.save(tmp_path, info)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["resolved"] == json.loads(json.dumps(info))
    assert RunConfig.load(tmp_path) == config


def test_git_commit_outside_a_checkout_is_none(tmp_path):
    assert git_commit(tmp_path) is None


@pytest.mark.parametrize(("edit", "says"), [
    ({"seeds": "2"}, "config.seeds = '2' is a str"),
    ({"total_frames": 1000.0}, "config.total_frames = 1000.0 is a float"),
    ({"tensorboard": 1}, "config.tensorboard = 1 is a int"),
    ({"seeds": True}, "config.seeds = True is a bool"),
    ({"agent": {"learning_rate": "0.001"}}, "agent.learning_rate = '0.001' is a str"),
    ({"agent": {"batch_size": 32.0}}, "agent.batch_size = 32.0 is a float"),
    ({"agent": {"learning_rate": -1}}, "agent.learning_rate"),
    ({"env": {"num_envs": "4"}}, "env.num_envs = '4' is a str"),
    ({"model": {"qubits": 5.0}}, "model.qubits = 5.0 is a float"),
    ({"agent": {"gammma": 0.9}}, "unknown agent field(s) gammma"),
    ({"chunk": 5}, "unknown config field(s) chunk"),
    ({"env": []}, "'env' must be a JSON object"),
])
def test_wrong_values_in_config_json_are_one_line_on_resume(tmp_path, capsys, edit, says):
    config = config_of("cartpole")
    config.save(tmp_path)
    data = json.loads((tmp_path / "config.json").read_text())
    for key, value in edit.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    (tmp_path / "config.json").write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="not a valid qrl run config"):
        RunConfig.load(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        guarded(lambda: cartpole.main(["--resume", str(tmp_path)]))
    err = capsys.readouterr().err.splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and says in err[0], err


@pytest.mark.parametrize(("change", "says"), [
    ({"seed": -1}, "seed (--seed) = -1"),
    ({"eval_every_frames": -1}, "eval_every_frames"),
    ({"checkpoint_minutes": float("nan")}, "finite"),
    ({"chunk_steps": 10**9}, "chunk_steps"),
    ({"seeds": 10**9}, "seeds (--seeds)"),
    ({"total_frames": 0}, "total_frames"),
    ({"env": EnvConfig(num_envs=0)}, "env.num_envs"),
])
def test_ranges_are_checked(change, says):
    with pytest.raises(ConfigError, match=says.replace("(", r"\(").replace(")", r"\)")):
        dataclasses.replace(config_of("cartpole"), **change).check()


@pytest.mark.parametrize("field", ["learning_rate", "lr_end"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_learning_rates_must_be_positive_and_finite(field, value):
    with pytest.raises(ConfigError):
        DDQNConfig(**{field: value})
