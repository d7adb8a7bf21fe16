"""The sweep: the paper's job grid, and running it with fake jobs (skip, resume, failures)."""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_figures import write_run

from experiments import sweep as sweep_cli
from qrl.models.variants import PAPER_VARIANTS
from qrl.sweep import local, plan
from qrl.train.runs import FINISHED, find_runs, run_status

# A stand-in for the training entry points: records how it was called, fails for the
# variants listed in argv[6], else writes a finished run folder in the fixed format.
FAKE_JOB = """
import json, pathlib, sys
out, mode, variant = pathlib.Path(sys.argv[1]), sys.argv[2], sys.argv[3]
seeds, frames, fail = int(sys.argv[4]), int(sys.argv[5]), sys.argv[6].split(",")
out.mkdir(parents=True, exist_ok=True)
with open(out / "calls.txt", "a") as fh:
    fh.write(mode + " " + " ".join(sys.argv[7:]) + "\\n")
print("fake job", variant, mode)
if variant in fail:
    print("fake job: deliberate failure", file=sys.stderr)
    sys.exit(3)
if variant == "C10Q":
    sys.exit(0)  # exits 0 without writing results.json
(out / "config.json").write_text(json.dumps({"variant": variant, "seeds": seeds,
                                             "total_frames": frames}))
(out / "metrics").mkdir(exist_ok=True)
for k in range(seeds):
    rec = {"kind": "train", "frames": frames, "episode_return": float(k)}
    (out / "metrics" / f"seed{k}.jsonl").write_text(json.dumps(rec) + "\\n")
(out / "results.json").write_text(json.dumps({"finished": True, "frames": frames,
    "wall_s": 1.0, "mean_last100_return": [float(k) for k in range(seeds)]}))
"""


@pytest.fixture
def fake_template(tmp_path):
    """fail -> a --command-template running FAKE_JOB, failing for the variants in `fail`."""
    script = tmp_path / "fake_job.py"
    script.write_text(FAKE_JOB)
    py = shlex.quote(sys.executable)
    return lambda fail: (f"{py} {shlex.quote(str(script))} {{out}} {{mode}} {{variant}} "
                         f"{{seeds}} {{frames}} {fail} {{args}}")


def test_paper_plan_counts_and_commands():
    jobs = plan.make_plan("paper")
    assert len(jobs) == 26 and sum(j.seeds for j in jobs) == 130
    assert {j.frames for j in jobs} == {10_000_000} and {j.seeds for j in jobs} == {5}
    for game in ("pong", "breakout"):
        assert sorted(j.variant for j in jobs if j.game == game) == sorted(
            [*PAPER_VARIANTS, "classical"])
    assert len({j.name for j in jobs}) == 26
    job = next(j for j in jobs if j.name == "D10Q-pong")
    out = Path("runs/paper/D10Q-pong")
    assert job.command(out, python="python") == [
        "python", "-m", "experiments.atari", "--variant", "D10Q", "--game", "pong",
        "--seeds", "5", "--frames", "10000000", "--out", str(out)]
    assert job.command(out, resume=True, python="py") == [
        "py", "-m", "experiments.atari", "--resume", str(out)]


def test_smoke_plan_and_narrowing():
    smoke = plan.make_plan("smoke")
    assert len(smoke) == 26 and {(j.frames, j.seeds) for j in smoke} == {(20_000, 2)}
    some = plan.make_plan("smoke", only="D10Q,classical", games="pong")
    assert [j.name for j in some] == ["D10Q-pong", "classical-pong"]
    some = plan.make_plan("paper", only=["D5D", "C15Q"], frames=1234, seeds=3)
    assert sorted(j.name for j in some) == ["C15Q-breakout", "C15Q-pong", "D5D-breakout",
                                             "D5D-pong"]
    assert {(j.frames, j.seeds) for j in some} == {(1234, 3)}
    with pytest.raises(ValueError, match="X9Q"):
        plan.make_plan("paper", only="X9Q")
    with pytest.raises(ValueError, match="protocol"):
        plan.make_plan("huge")


def test_extras_cartpole_and_small_networks():
    extras = plan.make_plan("paper", extras_only=True)
    assert [j.name for j in extras] == ["D5D-cartpole", "classical-small-pong",
                                        "classical-small-breakout"]
    cart = extras[0]
    args = cart.command(Path("o"), python="python")
    assert args[:3] == ["python", "-m", "experiments.cartpole"] and "--steps" in args
    assert "--game" not in args and "--frames" not in args
    assert len(plan.make_plan("paper", extras=True)) == 29


def test_dry_run_prints_one_line_per_job_and_summary(tmp_path, capsys):
    assert sweep_cli.main(["--protocol", "paper", "--dry-run", "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 27
    assert lines[-1].startswith("26 jobs, 130 runs") and "1,300,000,000 Atari frames" in lines[-1]
    assert all("-m experiments.atari --variant" in ln and "--frames 10000000" in ln
               for ln in lines[:-1])
    assert sweep_cli.main(["--protocol", "smoke", "--dry-run", "--only", "D10Q,classical",
                           "--games", "pong"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and lines[-1].startswith("2 jobs, 4 runs")
    assert "--seeds 2 --frames 20000 --out runs/smoke/D10Q-pong" in lines[0]
    assert sweep_cli.main(["--dry-run", "--only", "nope"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_dry_run_shows_skip_and_resume(tmp_path, capsys):
    write_run(tmp_path / "D5Q-pong", "D5Q", "pong")
    write_run(tmp_path / "D10Q-pong", "D10Q", "pong", finished=False)
    assert sweep_cli.main(["--dry-run", "--games", "pong", "--only", "D5Q,D10Q,C5Q",
                           "--out", str(tmp_path)]) == 0
    actions = {ln.split()[0]: ln.split()[1] for ln in capsys.readouterr().out.splitlines()[:-1]}
    assert actions == {"D5Q-pong": "skip", "D10Q-pong": "resume", "C5Q-pong": "start"}
    cart = plan.Job("D5D", "cartpole", 2, 100)
    (tmp_path / "D5D-cartpole" / "checkpoints").mkdir(parents=True)
    assert plan.job_action(cart, tmp_path / "D5D-cartpole") == "resume"
    assert cart.args(Path("o"), resume=True) == ["--resume", "o"]
    minatar = plan.Job("C5Q", "minatar", 2, 100)
    assert minatar.command(Path("o"), python="python") == [
        "python", "-m", "experiments.minatar", "--variant", "C5Q", "--seeds", "2", "--steps",
        "100", "--out", "o"]


def test_dead_attempt_without_checkpoint_is_set_aside(tmp_path, fake_template):
    out = tmp_path / "D5Q-pong"
    write_run(out, finished=False)
    (out / "checkpoints").rmdir()  # died before its first checkpoint: not resumable
    job = plan.Job("D5Q", "pong", 2, 100)
    assert plan.job_action(job, out) == "start"
    result = local.execute_job(job, out, local.template_command(fake_template("none")))
    assert result.outcome == "finished"
    assert len(list(out.glob("config.json.stale-*"))) == 1
    assert len(list(out.glob("metrics.stale-*"))) == 1
    assert "set aside" in (out / "job.log").read_text()
    assert [r.path for r in find_runs(tmp_path)] == [out]


def test_sweep_skips_resumes_and_survives_a_failure(tmp_path, fake_template, capsys):
    out = tmp_path / "smoke"
    write_run(out / "classical-pong", "classical", "pong")       # finished: skipped
    write_run(out / "D10Q-pong", "D10Q", "pong", finished=False)  # interrupted: resumed
    args = ["--protocol", "smoke", "--only", "D5Q,D10Q,C5Q,classical", "--games", "pong",
            "--out", str(out), "--command-template", fake_template("C5Q")]
    assert sweep_cli.main(args) == 1
    text = capsys.readouterr()
    assert not (out / "classical-pong" / "calls.txt").exists()
    assert (out / "D10Q-pong" / "calls.txt").read_text() == (
        f"resume --resume {out / 'D10Q-pong'}\n")
    assert (out / "D5Q-pong" / "calls.txt").read_text().startswith(
        "start --variant D5Q --game pong --seeds 2 --frames 20000 --out")
    for name in ("D5Q-pong", "D10Q-pong", "classical-pong"):
        assert run_status(out / name) == FINISHED
    log = (out / "C5Q-pong" / "job.log").read_text()
    assert "deliberate failure" in log and "# exit 3" in log
    table = {ln.split()[0]: ln.split() for ln in text.out.splitlines()}
    assert table["C5Q-pong"][1:3] == ["start", "failed"]
    assert table["D10Q-pong"][1:3] == ["resume", "finished"]
    assert table["classical-pong"][1:3] == ["skip", "skipped"]
    assert "FAILED C5Q-pong: exit 3" in text.err
    assert "1 failed" in text.out.splitlines()[-1]
    # run again without the failure: only the failed job runs
    assert sweep_cli.main(args[:-1] + [fake_template("none"), "--no-progress"]) == 0
    assert (out / "C5Q-pong" / "calls.txt").read_text().count("start") == 2
    assert (out / "D5Q-pong" / "calls.txt").read_text().count("\n") == 1
    assert {r.variant for r in find_runs(out)} == {"D5Q", "D10Q", "C5Q", "classical"}


def test_exit_zero_without_results_is_a_failure(tmp_path, fake_template):
    command = local.template_command(fake_template("none"))
    jobs = plan.make_plan("smoke", only="C10Q,D5D", games="breakout")
    results = local.run_local(jobs, tmp_path, command, parallel=2, progress=False)
    by_name = {r.job.name: r for r in results}
    assert [r.job.name for r in results] == ["D5D-breakout", "C10Q-breakout"]  # plan order
    assert by_name["D5D-breakout"].outcome == "finished"
    assert by_name["C10Q-breakout"].failed
    assert "does not say finished" in by_name["C10Q-breakout"].message
    assert local.mean_return(tmp_path / "D5D-breakout") == pytest.approx(0.5)


def test_missing_executable_and_bad_template(tmp_path, capsys):
    job = plan.Job("D5Q", "pong", 1, 10)
    result = local.execute_job(job, tmp_path / "j", lambda j, o, r: ["/nonexistent/binary"])
    assert result.failed and "could not start" in result.message
    assert sweep_cli.main(["--command-template", "{nope}", "--out", str(tmp_path)]) == 2
    assert "bad command template" in capsys.readouterr().err


def test_estimate_from_measured_fps(tmp_path, capsys):
    write_run(tmp_path / "D5Q-pong", "D5Q", "pong")  # fps 500 (seed 0) and 501 (seed 1)
    rows = plan.estimate_hours(plan.make_plan("paper", only="D5Q"), find_runs(tmp_path))
    hours = {job.name: h for job, _, h in rows}
    assert hours["D5Q-pong"] == pytest.approx(10_000_000 / 500.5 / 3600)
    assert hours["D5Q-breakout"] is None
    assert sweep_cli.main(["--only", "D5Q", "--estimate-from", str(tmp_path)]) == 0
    assert "for 1 of 2 jobs" in capsys.readouterr().out


@pytest.mark.slow
def test_ray_runs_two_fake_jobs(tmp_path, fake_template):
    pytest.importorskip("ray")
    from qrl.sweep.ray_runner import run_ray

    command = local.template_command(fake_template("C5D"))
    jobs = plan.make_plan("smoke", only="D5Q,C5D", games="pong")
    results = run_ray(jobs, tmp_path, "local", cpus_per_job=1, command=command,
                      progress=False, init_kwargs={"num_cpus": 2, "include_dashboard": False,
                                                   "_node_ip_address": "127.0.0.1"})
    assert [(r.job.name, r.outcome) for r in results] == [("D5Q-pong", "finished"),
                                                          ("C5D-pong", "failed")]
    assert json.loads((tmp_path / "D5Q-pong" / "results.json").read_text())["finished"]


def test_job_progress_reads_the_slowest_seed(tmp_path):
    path = write_run(tmp_path / "D5Q-pong", seeds=2, episodes=30, finished=False)
    with (path / "metrics" / "seed1.jsonl").open("a") as fh:
        fh.write('{"kind": "train", "frames": 45000, "episode_return": 1.0}\n{"kind": "tr')
    job = plan.Job("D5Q", "pong", 2, 60_000)
    assert local.last_frames(path / "metrics" / "seed1.jsonl") == 45_000  # cut line skipped
    assert local.job_progress(job, path) == pytest.approx(0.5)  # seed 0 is at 30,000
    assert local.job_progress(job, tmp_path / "not-started") == 0.0


def test_ray_missing_is_one_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    assert sweep_cli.main(["--only", "D5Q", "--games", "pong", "--out", str(tmp_path),
                           "--ray-address", "auto"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "qrl[cluster]" in err[0]


def test_job_env_shares_the_machine_between_parallel_jobs(monkeypatch):
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    assert local.job_env(1, None) is None
    two = local.job_env(2, None)
    assert two["XLA_PYTHON_CLIENT_PREALLOCATE"] == "false" and "XLA_FLAGS" not in two
    assert local.job_env(1, "0")["CUDA_VISIBLE_DEVICES"] == "0"


def test_parallel_cpu_jobs_get_one_core_each():
    assert [local.job_cpus(k, 2, None, [0, 1]) for k in range(3)] == [[0], [1], [0]]
    assert [local.job_cpus(k, 4, None, [4, 6]) for k in range(4)] == [[4], [6], [4], [6]]
    assert local.job_cpus(0, 3, None, [0, 1]) is None    # uneven: the OS balances
    assert local.job_cpus(0, 2, None, range(8)) is None  # enough cores for both
    assert local.job_cpus(0, 1, None, [0, 1]) is None    # alone: every core
    assert local.job_cpus(0, 2, "0", [0, 1]) is None     # GPU jobs keep their threads


@pytest.mark.skipif(shutil.which("taskset") is None, reason="needs taskset (util-linux)")
def test_a_pinned_job_runs_on_its_core_only():
    core = local.usable_cores()[-1]
    argv = local.pinned([sys.executable, "-c", "import os; print(sorted(os.sched_getaffinity(0)))"],
                        [core])
    assert subprocess.run(argv, capture_output=True, text=True, check=True).stdout.strip() \
        == f"[{core}]"
    assert local.pinned(["x"], None) == ["x"]


def test_finished_jobs_count_before_the_running_ones(tmp_path, fake_template, monkeypatch):
    """Skipped jobs are settled before any job starts (the bar counts them at once)."""
    jobs = plan.make_plan("smoke", only="D5Q,D10Q", games="pong")
    write_run(tmp_path / "D10Q-pong", "D10Q", "pong")  # finished, last in plan order
    seen = []
    show = local.show_progress
    monkeypatch.setattr(local, "show_progress", lambda bar, results, *a: (
        seen.append(sorted(results)), show(bar, results, *a)))
    results = local.run_local(jobs, tmp_path, local.template_command(fake_template("none")),
                              parallel=1, progress=False)
    assert seen[0] == ["D10Q-pong"]
    assert [r.outcome for r in results] == ["finished", "skipped"]


def test_a_sweeps_last_job_gets_the_whole_cpu(tmp_path, monkeypatch):
    """Jobs that share the CPU run on one core each; one left alone keeps every core."""
    import threading

    monkeypatch.setattr(local, "usable_cores", lambda: [0, 1])
    envs, both_running = {}, threading.Barrier(2, timeout=30)

    def fake_execute(job, out, command, env, stopper=None, cpus=None):
        envs[job.name] = cpus
        if len(jobs) == 2:
            both_running.wait()
        return local.JobResult(job, out, "start", "finished", 0)

    monkeypatch.setattr(local, "execute_job", fake_execute)
    for jobs in (plan.make_plan("smoke", only="D5Q,D10Q", games="pong"),
                 plan.make_plan("smoke", only="D5Q", games="pong")):
        envs.clear()
        local.run_local(jobs, tmp_path, parallel=2, progress=False)
        assert set(envs) == {j.name for j in jobs}
        if len(jobs) == 1:
            assert list(envs.values()) == [None]
        else:
            assert sorted(envs.values()) == [[0], [1]]


SLOW_JOB = """
import pathlib, signal, sys, time
out = pathlib.Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
def stop(signum, frame):
    (out / "stopped.txt").write_text("checkpointed")
    sys.exit(130)
signal.signal(signal.SIGINT, stop)
(out / "started.txt").write_text("yes")
time.sleep(60)
"""


def test_a_signal_stops_the_sweep_and_its_running_job(tmp_path, capsys):
    """SIGINT to the sweep reaches the running job once (it checkpoints and exits), no
    further job starts, and the sweep exits 130 saying how to continue."""
    import os
    import signal
    import threading
    import time

    script = tmp_path / "slow_job.py"
    script.write_text(SLOW_JOB)
    template = f"{shlex.quote(sys.executable)} {shlex.quote(str(script))} {{out}}"
    out = tmp_path / "sweep"
    first = out / "D5D-pong"
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN where pytest runs in the background

    def interrupt_when_started():
        deadline = time.monotonic() + 60
        while not (first / "started.txt").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt_when_started, daemon=True).start()
    code = sweep_cli.main(["--protocol", "smoke", "--only", "D5D,D5Q,D10Q", "--games", "pong",
                           "--out", str(out), "--command-template", template, "--no-progress"])
    assert code == 130
    assert (first / "stopped.txt").read_text() == "checkpointed"
    assert not (out / "D5Q-pong").exists() and not (out / "D10Q-pong").exists()
    table = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()}
    assert table["D5D-pong"].split()[2] == "interrupted"
    assert "not started" in table["D5Q-pong"] and "not started" in table["D10Q-pong"]
    assert signal.getsignal(signal.SIGINT) is before  # handlers restored
