"""The notebooks execute top to bottom (nbclient, python3 kernel) at small sizes."""

from __future__ import annotations

import importlib.util
import json
import runpy
from pathlib import Path

import pytest
from test_figures import assert_png, write_gradient_csv, write_run

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def execute(name: str, timeout: int = 600):
    """Run a notebook in a fresh python3 kernel started in notebooks/; the executed notebook."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=timeout, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()
    return nb


def outputs(nb) -> tuple[str, int]:
    """All stream text of a notebook and how many PNG images it displayed."""
    text, images = [], 0
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                text.append(out["text"])
            images += "image/png" in out.get("data", {})
    return "".join(text), images


def test_notebooks_match_their_generator(tmp_path):
    build = runpy.run_path(str(NOTEBOOKS / "build.py"))
    for name, cells in build["NOTEBOOKS"].items():
        fresh = nbformat.read(build["write"](name, cells, tmp_path), as_version=4)
        stored = nbformat.read(NOTEBOOKS / name, as_version=4)
        assert [c.source for c in stored.cells] == [c.source for c in fresh.cells], name
        code = [c.source for c in stored.cells if c.cell_type == "code"]
        assert all(not c.get("outputs") for c in stored.cells if c.cell_type == "code")
        for i, source in enumerate(code):
            compile(source, f"{name} cell {i}", "exec")  # at least valid Python


@pytest.mark.slow  # ~20-50 s on 2 CPU cores, mostly JAX compiles of the three gradients
def test_circuits_notebook(monkeypatch):
    monkeypatch.setenv("QRL_NB_QUBITS", "4")  # the smallest circuit keeps the compile short
    text, _ = outputs(execute("01_circuits.ipynb"))
    assert "paper-15q-Q4" in text and "paper-4q-Q4" not in text.split("\n\n")[0]
    assert "max |state - cirq|" in text
    for method in ("adjoint", "parameter_shift", "backprop"):
        assert f"{method}: max diff to backprop" in text
    assert "Rx(" in text  # the Cirq diagram was printed


def test_reproduce_notebook_on_fabricated_runs(tmp_path, monkeypatch):
    runs = tmp_path / "runs"
    write_run(runs / "D5Q-breakout", "D5Q", "breakout")
    write_run(runs / "classical-breakout", "classical", "breakout", slope=0.05)
    write_gradient_csv(runs / "gv" / "gradient_variance.csv")
    figs = tmp_path / "figs"
    monkeypatch.setenv("QRL_NB_RUNS", str(runs))
    monkeypatch.setenv("QRL_NB_FIGURES", str(figs))
    monkeypatch.setenv("QRL_NB_SMOOTH", "5")
    text, images = outputs(execute("03_reproduce.ipynb"))
    assert "2 run folders" in text and "missing (" in text
    assert images == 2
    assert_png(figs / "breakout.png")
    assert_png(figs / "gradient_variance.png")
    assert not (figs / "pong.png").exists()
    assert "device-hours for 2 of 29 jobs" in text


@pytest.mark.slow
def test_cartpole_notebook_trains_and_plots(tmp_path, monkeypatch):
    if importlib.util.find_spec("experiments.cartpole") is None:
        pytest.skip("experiments.cartpole is not there yet")
    out = tmp_path / "cartpole"
    monkeypatch.setenv("QRL_NB_STEPS", "1000")
    monkeypatch.setenv("QRL_NB_SEEDS", "1")
    monkeypatch.setenv("QRL_NB_OUT", str(out))
    _, images = outputs(execute("02_cartpole.ipynb"))
    assert images == 1
    assert json.loads((out / "results.json").read_text())["finished"] is True
    assert_png(out / "returns.png")
