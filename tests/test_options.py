"""The training options are declared once (experiments/options.py): every CLI's flags come
from the table, the flags users typed before it still parse, and a config.json saved
before the learning rate's rename still loads and resumes."""

import json
import re
from pathlib import Path

import pytest

from experiments import atari, cartpole, minatar
from experiments._cli import path_arg
from experiments.options import OPTIONS
from qrl.train.config import RunConfig

CLIS = {"cartpole": cartpole, "minatar": minatar, "atari": atari}
ROOT = Path(__file__).resolve().parents[1]

# Every flag of each CLI's --help before the table (commit 065e0c5), as users type them.
FLAGS_BEFORE = {
    "cartpole": "--variant --arch --protocol --symbol-order --seeds --seed --steps --envs --env "
                "--diff --qubits --reupload --output-scaling --layers --init "
                "--encoder-activation --input-scaling --reward-scale --lr --lr-end --loss "
                "--batch-size --train-freq --target-period --lr-trunk --lr-angles --lr-circuit "
                "--lr-head --lr-input-scale --lr-output-scale --shots --engine --eval-every "
                "--chunk --out --resume --from-step --no-tensorboard",
    "minatar": "--game --variant --arch --symbol-order --seeds --seed --steps --envs --lr "
               "--lr-end --loss --batch-size --train-freq --target-period --lr-trunk "
               "--lr-angles --lr-circuit --lr-head --lr-input-scale --lr-output-scale "
               "--buffer-size --epsilon-steps --output-scaling --qubits --layers --init "
               "--encoder-activation --input-scaling --reward-scale --shots --diff --engine "
               "--conv --eval-every --chunk --out --resume --from-step --no-tensorboard",
    "atari": "--variant --arch --game --seeds --seed --frames --envs --sticky --episodic-life "
             "--serve --atari-env --protocol --actions --lr --lr-trunk --lr-angles "
             "--lr-circuit --lr-head --lr-input-scale --lr-output-scale --buffer "
             "--learning-starts --diff --shots --engine --conv --symbol-order --qubits "
             "--reupload --identity-init --output-scaling --layers --init --encoder-activation "
             "--input-scaling --reward-scale --eval-every --eval-episodes --eval-max-steps "
             "--seed-axis --checkpoint-every --checkpoint-minutes --out --resume --from-step "
             "--dry-run --no-tensorboard",
}


def flags(parser) -> dict[str, object]:
    """{long flag: its argparse action} of a parser (help left out)."""
    return {a.option_strings[-1]: a for a in parser._actions if a.option_strings
            and a.option_strings[-1] != "--help"}


@pytest.mark.parametrize("name", list(CLIS))
def test_each_cli_takes_exactly_its_presets_rows(name):
    """A CLI that declares a flag of its own (or drops a row) fails here: its parser holds
    exactly the table's rows tagged for its env, each with the row's type and choices."""
    cli = CLIS[name]
    rows = {o.flag: o for o in cli.PRESET.options()}
    actions = flags(cli.parser())
    assert set(actions) == set(rows)
    for flag, action in actions.items():
        row = rows[flag]
        want = path_arg if row.type is Path else row.type
        assert action.type is (None if row.switch else want), flag
        if row.choices is not None:
            assert tuple(action.choices) == tuple(row.choices), flag
        assert action.dest == row.name, flag


@pytest.mark.parametrize("name", list(CLIS))
def test_the_flags_typed_before_the_table_still_parse(name):
    assert set(FLAGS_BEFORE[name].split()) <= set(flags(CLIS[name].parser()))


def test_each_flag_is_declared_once():
    """The done-when grep: one `Option("--flag"` row per flag in the whole tree, and no
    `add_argument` in the training CLIs."""
    rows = [o.flag for o in OPTIONS]
    assert len(rows) == len(set(rows))
    declared = {}
    for path in (ROOT / "experiments").glob("*.py"):
        for flag in re.findall(r'Option\(\s*f?"(--[a-z0-9-]+)"', path.read_text()):
            declared.setdefault(flag, []).append(path.name)
    assert all(where == ["options.py"] for where in declared.values()), declared
    for name in CLIS:
        assert "add_argument" not in (ROOT / "experiments" / f"{name}.py").read_text(), name


def test_protocol_defaults_come_from_the_protocols():
    """A flag whose protocols agree defaults to their value; where they differ it defaults
    to None (the chosen protocol's value is filled in) and its help names each."""
    lr = flags(atari.parser())["--lr"]
    assert lr.default is None and "--protocol released: 0.0003" in lr.help
    assert flags(cartpole.parser())["--lr"].default == [1e-3]
    batch = flags(cartpole.parser())["--batch-size"]
    assert batch.default is None and "--protocol cleanqrl: 16" in batch.help
    args = cartpole.parser().parse_args(["--variant", "pqc", "--protocol", "cleanqrl"])
    assert cartpole.config_from_args(args).agent.batch_size == 16
    assert flags(minatar.parser())["--buffer-size"].default == minatar.MINATAR_AGENT.buffer_size


def old_form(d: dict) -> dict:
    """A config dict as written before the rename (agent.lr_start, grid_lr)."""
    d = json.loads(json.dumps(d))
    d["agent"]["lr_start"] = d["agent"].pop("learning_rate")
    if "grid_learning_rate" in d:
        d["grid_lr"] = d.pop("grid_learning_rate")
    return d


def test_an_old_config_dict_loads_with_the_new_names():
    args = cartpole.parser().parse_args(["--variant", "mlp", "--lr", "3e-3", "1e-3"])
    config = cartpole.config_from_args(args)
    old = old_form(config.to_dict())
    assert "learning_rate" not in json.dumps(old)
    assert RunConfig.from_dict(old) == config


def test_a_hand_edit_of_an_old_run_folder_names_only_the_edit(tmp_path):
    """The history's last record (written before the rename) is read with the new names,
    so the edit line is the user's edit, not a renamed field."""
    from qrl.train import config_record

    config = cartpole.config_from_args(cartpole.parser().parse_args(["--variant", "mlp"]))
    old = old_form(config.to_dict())
    (tmp_path / "config.json").write_text(json.dumps(old, indent=2) + "\n")
    record = {"event": "start", "time": "t", "config": old, "resolved": {},
              "sha256": config_record.file_sha256(tmp_path / "config.json")}
    (tmp_path / config_record.HISTORY).write_text(json.dumps(record) + "\n")
    edited = dict(old, eval_every_frames=500)
    (tmp_path / "config.json").write_text(json.dumps(edited, indent=2) + "\n")
    loaded = RunConfig.load(tmp_path)
    assert loaded.agent.learning_rate == config.agent.learning_rate
    assert config_record.hand_edits(tmp_path, loaded) == {"eval_every_frames": (10_000, 500)}


@pytest.mark.slow  # a training run; the renamed fields' loader is tested fast
def test_an_old_run_folder_resumes_through_the_cli(tmp_path, capsys):
    """A run stopped, its config.json and history rewritten as the code before the rename
    wrote them (agent.lr_start), resumed with `--resume`: it finishes, says no edit, and
    the resumed updates run at the saved rate (not the default's 1e-3)."""
    from experiments._cli import guarded
    from qrl.train import config_record
    from qrl.train.control import Interrupted
    from qrl.train.runner import run
    from tests.test_training import cartpole_config, read_metrics

    config = cartpole_config(total_frames=300, eval_every_frames=300)
    config = RunConfig.from_dict(dict(config.to_dict(), agent=dict(
        config.to_dict()["agent"], learning_rate=3e-3)))
    part = tmp_path / "part"
    with pytest.raises(Interrupted):
        run(config, part, stop_after_chunks=2)
    saved = json.loads((part / "config.json").read_text())
    (part / "config.json").write_text(json.dumps(old_form(saved), indent=2) + "\n")
    history = [json.loads(line) for line in
               (part / config_record.HISTORY).read_text().splitlines()]
    for record in history:
        record["config"] = old_form(record["config"])
        record["sha256"] = config_record.file_sha256(part / "config.json")
    (part / config_record.HISTORY).write_text("".join(json.dumps(r) + "\n" for r in history))
    capsys.readouterr()
    with pytest.raises(SystemExit) as done:
        guarded(lambda: cartpole.main(["--resume", str(part)]))
    out, err = capsys.readouterr()
    assert done.value.code == 0, err
    assert json.loads(out.splitlines()[-1])["finished"] and "edited" not in err
    resumed = [r for _, r in read_metrics(part, config.seeds)
               if r["kind"] == "train"
               and r["frames"] > 2 * config.chunk_steps * config.env.num_envs
               and r.get("lr") is not None]
    assert resumed and all(r["lr"] == pytest.approx(3e-3) for r in resumed)
