"""`python -m benchmarks.gpu --quick` on the CPU: one JSON with every section's fields."""

import json

import pytest

from benchmarks import gpu
from benchmarks.gpu_estimate import protocol_estimate, proxy

pytest.importorskip("cirq")


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """`--quick` without the training loop (whose compile alone takes a minute here)."""
    out = tmp_path_factory.mktemp("gpu")
    assert gpu.main(["--out", str(out), "--quick", "--skip", "train"]) == 0
    return json.loads((out / gpu.RESULT).read_text())


def rows(result, key):
    section = result["sections"][key]
    assert section["status"] == "ok", (key, section)
    return section["rows"]


@pytest.mark.slow  # the whole --quick check: 1-2 min, and its time boxes trip on a loaded CPU
def test_device_and_defaults(result):
    dev = result["device"]
    assert dev["platform"] == "cpu" and dev["device_count"] >= 1
    assert dev["matmul_rel_error_highest"] < 1e-5
    assert dev["buffer_1m_5_seeds_bytes"] > 30e9
    assert dev["cirq"][0].isdigit()  # a version, not "not importable"
    defaults = next(r for r in rows(result, "device") if r["item"] == "defaults")
    assert defaults["seed_axis"]["D15Q"] == "map" and defaults["seed_axis"]["D5Q"] == "vmap"
    assert defaults["engine"]["15"] == "host"  # on this CPU (a GPU: blocks)


@pytest.mark.slow  # the whole --quick check: 1-2 min, and its time boxes trip on a loaded CPU
def test_cirq_agreement_is_small(result):
    checks = rows(result, "cirq")
    assert [(r["arch"], r["engine"]) for r in checks] == [("paper", "blocks"),
                                                         ("released", "blocks")]
    for r in checks:
        assert r["qubits"] == 5 and r["max_abs_error"] < 1e-5 and r["ok"], r


@pytest.mark.slow  # the whole --quick check: 1-2 min, and its time boxes trip on a loaded CPU
def test_gradients_agree(result):
    ref, adjoint = rows(result, "gradients")
    assert ref["diff"] == "parameter_shift" and ref["grad_scale"] > 1e-2
    assert (adjoint["engine"], adjoint["diff"]) == ("blocks", "adjoint")
    assert max(adjoint["max_abs_diff_inputs"], adjoint["max_abs_diff_weights"]) < 1e-4


@pytest.mark.slow  # the whole --quick check: 1-2 min, and its time boxes trip on a loaded CPU
def test_timings_sections_and_budget(result):
    (sim,) = rows(result, "simulator")
    assert (sim["engine"], sim["seeds"], sim["batch"]) == ("blocks", 2, 8)
    assert sim["forward_s"] > 0 and sim["grad_s"] > 0 and sim["compile_s"] > 0
    assert result["sections"]["train:D5Q"]["status"] == "skipped"
    assert result["estimate"]["jobs_total"] == 26 and result["estimate"]["measured_jobs"] == 0
    assert result["wall_s"] < result["budget_s"]
    assert result["command"] == "python -m benchmarks.gpu --out {} --quick --skip train".format(
        result["command"].split()[4])


@pytest.mark.slow
def test_quick_with_training(tmp_path):
    assert gpu.main(["--out", str(tmp_path), "--quick", "--skip", "cirq", "gradients",
                     "simulator"]) == 0
    result = json.loads((tmp_path / gpu.RESULT).read_text())
    (train,) = rows(result, "train:D5Q")
    assert train["variant"] == "D5Q" and train["frames_per_s_per_seed"] > 0
    est = result["estimate"]
    assert est["measured_jobs"] == 8 and est["total_hours"] > 0  # the 5-qubit jobs
    assert est["rates_frames_per_s_per_seed"]["D5Q"] == train["frames_per_s_per_seed"]


def test_proxies():
    measured = {"D5Q": 1.0, "C15Q": 2.0, "classical": 3.0}
    assert proxy("C5D", measured) == "D5Q"
    assert proxy("D15D", measured) == "C15Q"
    assert proxy("D10Q", measured) is None and proxy("nature", measured) is None
    est = protocol_estimate([{"variant": "D5Q", "frames_per_s_per_seed": 1000.0}], None)
    hours = {j["job"]: j["hours"] for j in est["jobs"]}
    assert hours["C5Q-pong"] == pytest.approx(1e7 / 1000 / 3600, abs=0.01)
    assert hours["D10Q-pong"] is None


def test_failures_are_isolated(tmp_path):
    broken = gpu.run_step(gpu.Step("no-such-section", None, 60), 60, True, tmp_path)
    assert broken["status"] == "error" and "no-such-section" in " ".join(broken["stderr_tail"])
    hung = gpu.run_step(gpu.Step("device", None, 60), 0.2, True, tmp_path)
    assert hung["status"] == "timeout"


def test_budget_skips_sections(tmp_path):
    result = gpu.check(tmp_path, True, budget_s=gpu.RESERVE_S + 1)
    assert {s["status"] for s in result["sections"].values()} == {"skipped"}
    saved = json.loads((tmp_path / gpu.RESULT).read_text())
    assert saved["estimate"]["measured_jobs"] == 0


@pytest.mark.parametrize("backend", ["gpu", "tpu"])
def test_seed_axis_is_vmap_off_cpu(backend):
    from qrl.train.seed_axis import resolve_seed_axis

    variants = ("D5Q", "D10Q", "D15Q", "C15Q", "C15D", "classical", "nature", "classical-small")
    on_cpu = {v: resolve_seed_axis("auto", v, backend="cpu") for v in variants}
    assert on_cpu["D15Q"] == "map" and on_cpu["classical"] == "unroll"  # CPU rules differ
    assert {resolve_seed_axis("auto", v, backend=backend) for v in variants} == {"vmap"}
    assert resolve_seed_axis("unroll", "D15Q", backend=backend) == "unroll"  # explicit wins
