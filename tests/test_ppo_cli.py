"""`--algo ppo` on the training CLIs: a PPO run writes DQN's run folder (config.json with
algo ppo, records with PPO's metrics, checkpoints), resumes exactly, and refuses bad input
(and the other algorithm's flags) with one line, exit 2.

Planted bugs each test caught (one at a time, then restored): `ppo_agent_config` dropping
the given options (--clip-eps ignored): test_a_ppo_run_writes_its_folder; the rollout
buffer restored empty on resume (`PPOStepper.restore`): test_a_stopped_ppo_run_resumes_exactly;
`algo_parser` not checking the other algorithm's flags: test_bad_ppo_input_is_one_line;
`to_dict` writing "algo" for DQN runs: test_configs_round_trip_and_old_ones_are_dqn.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from experiments import cartpole, minatar
from qrl.agents.config import DDQNConfig
from qrl.agents.ppo.config import PPOConfig
from qrl.models.qnetwork import ModelConfig
from qrl.train.checkpoint import Checkpoints
from qrl.train.config import EnvConfig, RunConfig
from qrl.train.control import Interrupted
from qrl.train.runner import run

from conftest import main_exit

TINY = ["--seeds", "2", "--envs", "2", "--num-steps", "16", "--minibatches", "2",
        "--update-epochs", "1", "--no-tensorboard"]


def records(out: Path, seeds: int = 2) -> list[dict]:
    rows = []
    for k in range(seeds):
        for line in (out / "metrics" / f"seed{k}.jsonl").read_text().splitlines():
            rec = json.loads(line)
            rec.pop("fps", None)
            rows.append(rec)
    return rows


def final_arrays(out: Path) -> list[np.ndarray]:
    """Every array of the run's newest checkpoint (its whole PPO state)."""
    import orbax.checkpoint as ocp

    ckpt = Checkpoints(out / "checkpoints")
    step = ckpt.latest()
    ckpt.close()
    tree = ocp.PyTreeCheckpointer().restore(out / "checkpoints" / str(step) / "state")
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def ppo_config(**kw) -> RunConfig:
    agent = PPOConfig(num_steps=16, num_minibatches=2, update_epochs=1)
    base = dict(env=EnvConfig("CartPole-v1", "jax", num_envs=2),
                model=ModelConfig(variant="mlp-small"), agent=agent, algo="ppo", seeds=2,
                total_frames=240, chunk_steps=20, eval_every_frames=80, eval_episodes=2,
                eval_max_steps=50, checkpoint_every_chunks=2, tensorboard=False)
    return RunConfig(**(base | kw))


def test_a_ppo_run_writes_its_folder(capsys, tmp_path):
    out = tmp_path / "run"
    code, stdout, err = main_exit(capsys, cartpole, "--algo", "ppo", "--variant", "mlp", *TINY,
                                  "--steps", "256", "--chunk", "32", "--eval-every", "128",
                                  "--clip-eps", "0.3", "--ent-coef", "0", "--value-clip", "off",
                                  "--out", out)
    assert code == 0, err
    assert json.loads(stdout.splitlines()[-1])["finished"]
    saved = json.loads((out / "config.json").read_text())
    assert saved["algo"] == "ppo"
    assert saved["agent"]["clip_eps"] == 0.3 and saved["agent"]["ent_coef"] == 0.0
    assert saved["agent"]["clip_value"] is None and saved["agent"]["num_steps"] == 16
    assert "num_envs" not in saved["agent"] and saved["env"]["num_envs"] == 2
    config = RunConfig.load(out)
    assert config.algo == "ppo" and config.agent.total_timesteps == 256
    from qrl.train.ppo_loop import ppo_stepper

    assert ppo_stepper(config).config == config.agent  # the stepper trains what was saved
    rows = records(out)
    train = [r for r in rows if r["kind"] == "train"]
    assert train and [r for r in rows if r["kind"] == "eval"]
    assert not {"td_loss", "mean_q", "epsilon"} & set(train[-1])
    metrics = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "lr")
    assert all(train[-1][m] is not None for m in metrics)
    assert 0 < train[-1]["entropy"] <= np.log(2) + 1e-6  # two actions
    assert 0 <= train[-1]["clip_frac"] <= 1
    assert sum(r["updates"] for r in train if r["frames"] <= 256) <= 2 * 8  # 8 rounds a seed


@pytest.mark.slow  # an end-to-end run: make test-slow (CI time)
def test_a_diverging_ppo_run_keeps_no_ruined_checkpoint(tmp_path, capsys):
    """Adam at 1e4, not annealed: the first PPO round (vector step 48) takes the parameters
    from norm ~7 to ~4e5 (finite: no NaN stop). The divergence guard judges PPO's
    parameters as DQN's (`divergence.params_of`): checkpoints 80 and 120 are not saved,
    that is said, and checkpoint 40 (before any round) stays the newest. (At 1e6 the round
    gives NaN at once and the NaN stop names checkpoint 40.)"""
    agent = PPOConfig(num_steps=48, num_minibatches=2, update_epochs=1, lr=1e4,
                      anneal_lr=False)
    run(ppo_config(agent=agent, eval_every_frames=0), tmp_path / "r")
    err = capsys.readouterr().err
    assert "step 80 was not saved: its parameter norm" in err
    assert Checkpoints(tmp_path / "r" / "checkpoints").latest() == 40


@pytest.mark.slow  # ~20-40 s of compiling the conv actor and critic (CI time)
def test_a_minatar_ppo_run_trains_a_policy_over_the_games_actions(capsys, tmp_path):
    """`experiments.minatar --algo ppo`: a Breakout run writes a PPO folder whose records
    carry PPO's metrics; the first rounds' entropy lies in (log 2, log 3]: a policy over
    Breakout's 3 actions (not 2, not a Q-network's argmax)."""
    out = tmp_path / "mn"
    code, stdout, err = main_exit(capsys, minatar, "--algo", "ppo", "--game", "breakout",
                                  "--variant", "minatar-small", *TINY, "--steps", "128",
                                  "--chunk", "32", "--eval-every", "0", "--out", out)
    assert code == 0, err
    assert json.loads(stdout.splitlines()[-1])["finished"]
    saved = json.loads((out / "config.json").read_text())
    assert saved["algo"] == "ppo" and "Breakout" in saved["env"]["name"]
    train = [r for r in records(out) if r["kind"] == "train"]
    learned = [r for r in train if r["entropy"] is not None]
    assert learned and all(0 < r["entropy"] <= np.log(3) + 1e-6 for r in learned)
    # a few small updates keep the first policy near uniform over 3 actions: above log 2
    assert learned[0]["entropy"] > np.log(2) + 0.1
    assert all(r["value_loss"] is not None and np.isfinite(r["value_loss"]) for r in learned)


@pytest.mark.slow  # CI time; test_ppo_loop's checkpoint-resume test stays fast
def test_a_stopped_ppo_run_resumes_exactly(capsys, tmp_path):
    """Stopped after 2 chunks (step 40: mid-round, the rollout part-filled), resumed with
    the CLI's --resume: the same records and final state as an uninterrupted run."""
    config = ppo_config()
    full, part = tmp_path / "full", tmp_path / "part"
    results = run(config, full)
    assert results["finished"] and results["frames"] == 240
    with pytest.raises(Interrupted):
        run(config, part, stop_after_chunks=2)
    assert Checkpoints(part / "checkpoints").latest() == 40
    code, _, err = main_exit(capsys, cartpole, "--resume", part)
    assert code == 0, err
    assert records(full) == records(part)
    for a, b in zip(final_arrays(full), final_arrays(part), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow  # ~40 s of compiling the circuit actor, critic and their update alone
def test_pqc_ppo_runs(capsys, tmp_path):
    out = tmp_path / "pqc"
    code, stdout, err = main_exit(capsys, cartpole, "--algo", "ppo", "--variant", "pqc",
                                  "--layers", "1", "--engine", "pairs", *TINY, "--seeds", "1",
                                  "--steps", "64", "--chunk", "32", "--eval-every", "0",
                                  "--out", out)
    assert code == 0, err
    assert json.loads(stdout.splitlines()[-1])["finished"]
    config = RunConfig.load(out)
    assert config.model.arch == "pqc" and config.model.output_scaling


BAD = [
    (cartpole, ["--algo", "ppo", "--batch-size", "32"], "--batch-size is DQN's"),
    (cartpole, ["--algo", "ppo", "--protocol", "cleanqrl"], "--protocol is DQN's"),
    (cartpole, ["--clip-eps", "0.3"], "--clip-eps is PPO's (--algo ppo)"),
    (cartpole, ["--algo", "ppo", "--minibatches", "3"], "must divide"),
    (cartpole, ["--algo", "ppo", "--clip-eps", "0"], "finite number > 0"),
    (cartpole, ["--algo", "ppo", "--gae-lambda", "2"], "probability"),
    (cartpole, ["--algo", "ppo", "--anneal-lr", "maybe"], "on or off"),
    (cartpole, ["--algo", "ppo", "--critic", "nature"], "invalid choice"),
    (cartpole, ["--algo", "ppo", "--steps", "100"], "less than one PPO rollout"),
    (cartpole, ["--algo", "a2c"], "invalid choice"),
    (minatar, ["--algo", "ppo", "--loss", "huber"], "--loss is DQN's"),
    (minatar, ["--num-steps", "8"], "--num-steps is PPO's"),
]


@pytest.mark.parametrize(("module", "argv", "says"), BAD,
                         ids=[f"{m.__name__.split('.')[-1]}{' '.join(a)}" for m, a, _ in BAD])
def test_bad_ppo_input_is_one_line(capsys, tmp_path, module, argv, says):
    out = tmp_path / "run"
    code, _, err = main_exit(capsys, module, *argv, "--out", out)
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and says in err[0], err
    assert not out.exists()


def test_configs_round_trip_and_old_ones_are_dqn():
    ppo = ppo_config()
    assert RunConfig.from_dict(json.loads(json.dumps(ppo.to_dict()))) == ppo
    dqn = RunConfig(agent=DDQNConfig(frame_skip=1))
    saved = dqn.to_dict()
    assert "algo" not in saved  # a DQN config.json as before PPO
    assert RunConfig.from_dict(saved) == dqn and RunConfig.from_dict(saved).algo == "dqn"


def test_each_algo_parser_takes_exactly_its_rows():
    for module in (cartpole, minatar):
        for algo, preset in module.PRESETS.items():
            actions = {a.option_strings[-1] for a in module.parser(algo)._actions
                       if a.option_strings and a.option_strings[-1] != "--help"}
            assert actions == {o.flag for o in preset.options()}, (module, algo)
    assert "--clip-eps" not in {o.flag for o in cartpole.PRESET.options()}


@pytest.mark.parametrize(("edit", "frozen"), [({"agent": {"num_steps": 32}}, True),
                                              ({"algo": "dqn"}, True),
                                              ({"agent": {"clip_eps": 0.1}}, False)])
def test_a_resume_refuses_edits_of_the_ppo_state_layout(tmp_path, edit, frozen):
    """A hand edit of config.json that changes the checkpoint's layout (the rollout length,
    the algorithm) is refused on resume; a PPO rate or range edit is applied."""
    from qrl.errors import ConfigError
    from qrl.train import config_record

    config = ppo_config()
    config.save(tmp_path)
    config_record.append(tmp_path, config, "start")
    saved = json.loads((tmp_path / "config.json").read_text())
    saved = {**saved, **{k: v for k, v in edit.items() if k != "agent"}}
    saved["agent"] = {**saved["agent"], **edit.get("agent", {})}
    (tmp_path / "config.json").write_text(json.dumps(saved))
    if edit.get("algo") == "dqn":
        saved.pop("agent")  # a DQN agent of defaults: only the algorithm is edited
        (tmp_path / "config.json").write_text(json.dumps(saved))
    loaded = RunConfig.load(tmp_path)
    if frozen:
        with pytest.raises(ConfigError, match="undo the edit"):
            config_record.hand_edits(tmp_path, loaded)
    else:
        assert config_record.hand_edits(tmp_path, loaded) == {"agent.clip_eps": (0.2, 0.1)}
