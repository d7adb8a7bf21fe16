"""Write the notebooks (outputs stripped): `python notebooks/build.py`.

Each notebook reads its sizes from QRL_NB_* environment variables, so tests can run it small.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

ROOT_CELL = '''\
import os
from pathlib import Path

# the repository root, whether the kernel started in notebooks/ or at the root
ROOT = Path.cwd().parent if Path.cwd().name == "notebooks" else Path.cwd()'''

CIRCUITS = [
    new_markdown_cell("""\
# 01 · The paper's circuits

Lockwood & Si's hybrid Q-network feeds encoder outputs into a variational circuit: 3 encoding
layers (angles from the encoder), a QCNN layer, 3 trainable layers, then either quantum
pooling down to one qubit per action (`Q` output) or `<Z_i>` readouts into a dense layer
(`D` output). This notebook builds the circuits of Table 1 with `qrl.quantum.build_circuit`,
draws one with Cirq, checks it against Cirq's simulator, and compares the three gradients."""),
    new_code_cell(ROOT_CELL + '''
QUBITS = int(os.environ.get("QRL_NB_QUBITS", "5"))  # the circuit drawn and checked
ACTIONS = int(os.environ.get("QRL_NB_ACTIONS", "4"))  # Breakout has 4 actions, Pong 6'''),
    new_code_cell('''\
import cirq
import jax
import jax.numpy as jnp
import numpy as np

from qrl.quantum import DIFF_METHODS, build_circuit, compile_circuit
from qrl.quantum.compile import final_state'''),
    new_markdown_cell("## The circuits of Table 1 (sizes for Breakout's 4 actions)"),
    new_code_cell('''\
print(f"{'circuit':<14}{'gates':>7}{'inputs':>8}{'weights':>9}{'readouts':>10}")
for n in (5, 10, 15):
    for output in ("D", "Q"):
        c = build_circuit("paper", n, 4, output)
        print(f"{c.name:<14}{c.gate_count():>7}{c.n_inputs:>8}{c.n_weights:>9}"
              f"{c.n_readouts:>10}")'''),
    new_markdown_cell("## One circuit, its layers, and a Cirq drawing"),
    new_code_cell('''\
circuit = build_circuit("paper", QUBITS, ACTIONS, "Q")
for layer in circuit.layers:
    print(f"{layer.name:<10} x{layer.repeats}: {len(layer.gates)} gates")
rng = np.random.default_rng(0)
inputs = rng.uniform(-np.pi, np.pi, circuit.n_inputs)
weights = rng.uniform(-1, 1, circuit.n_weights)'''),
    new_code_cell('''\
def cirq_gate(name, value):
    """qrl gate names in Cirq conventions: rx.. are rotations, x.. power gates (exponent)."""
    return {
        "rx": cirq.rx, "ry": cirq.ry, "rz": cirq.rz,
        "x": lambda t: cirq.XPowGate(exponent=t), "y": lambda t: cirq.YPowGate(exponent=t),
        "z": lambda t: cirq.ZPowGate(exponent=t),
        "xx": lambda t: cirq.XXPowGate(exponent=t), "yy": lambda t: cirq.YYPowGate(exponent=t),
        "zz": lambda t: cirq.ZZPowGate(exponent=t),
        "cnot": lambda t: cirq.CNOT, "cz": lambda t: cirq.CZ,
    }[name](value)


qubits = cirq.LineQubit.range(circuit.n_qubits)
ops = [cirq_gate(name, value).on(*(qubits[q] for q in qs))
       for name, qs, value in circuit.bind(inputs, weights)]
cirq_circuit = cirq.Circuit(ops)
print(f"{len(ops)} gates in {len(cirq_circuit)} moments; the first encoding layer:")
first = len(circuit.layers[0].gates)
print(cirq.Circuit(ops[:first]))'''),
    new_markdown_cell("## The same circuit in Cirq's simulator"),
    new_code_cell('''\
ref = cirq.Simulator(dtype=np.complex128).simulate(cirq_circuit, qubit_order=qubits)
ours = np.asarray(final_state(circuit, inputs, weights))
state_error = float(np.max(np.abs(ours - ref.final_state_vector)))
index = {q: i for i, q in enumerate(qubits)}
ref_readouts = np.array([
    cirq.PauliString({qubits[q]: cirq.Z for q in zs}).expectation_from_state_vector(
        ref.final_state_vector, index).real
    for zs in circuit.readouts])
run = jax.jit(compile_circuit(circuit))
readouts = np.asarray(run(jnp.asarray(inputs[None], jnp.float32), jnp.asarray(weights)))[0]
readout_error = float(np.max(np.abs(readouts - ref_readouts)))
print(f"max |state - cirq| = {state_error:.2e}, max |readouts - cirq| = {readout_error:.2e}")
assert state_error < 1e-4 and readout_error < 1e-4'''),
    new_markdown_cell("""\
## Three gradients

`compile_circuit(circuit, diff=...)` differentiates the readouts by the adjoint method (the
paper's simulator), the parameter-shift rule (what hardware would need) or plain `jax.grad`
through the simulation (`backprop`). They must agree."""),
    new_code_cell('''\
batch = jnp.asarray(rng.uniform(-np.pi, np.pi, (2, circuit.n_inputs)), jnp.float32)
w = jnp.asarray(weights, jnp.float32)
cotangent = jnp.asarray(rng.normal(size=(2, circuit.n_readouts)), jnp.float32)

grads = {}
for method in DIFF_METHODS:
    f = compile_circuit(circuit, diff=method)
    def loss(x, w, f=f):
        return jnp.sum(f(x, w) * cotangent)
    grads[method] = jax.jit(jax.grad(loss, argnums=(0, 1)))(batch, w)
for method in DIFF_METHODS:
    dx, dw = grads[method]
    ex = float(jnp.max(jnp.abs(dx - grads["backprop"][0])))
    ew = float(jnp.max(jnp.abs(dw - grads["backprop"][1])))
    print(f"{method:>16}: max diff to backprop, inputs {ex:.1e}, weights {ew:.1e}")
    assert ex < 1e-3 and ew < 1e-3'''),
]

CARTPOLE = [
    new_markdown_cell("""\
# 02 · A hybrid agent on CartPole

The paper's sanity check (Fig. "Hybrid Quantum-Classical System D5D on CartPole"): the same
hybrid model that fails on Atari learns CartPole. This trains D5D with the project's CLI,
`python -m experiments.cartpole`, then plots the returns over seeds. Tens of thousands of
steps take minutes on a CPU (the circuit is simulated); set `QRL_NB_STEPS` to change it."""),
    new_code_cell(ROOT_CELL + '''
VARIANT = os.environ.get("QRL_NB_VARIANT", "D5D")
STEPS = int(os.environ.get("QRL_NB_STEPS", "10000"))  # env steps per seed
SEEDS = int(os.environ.get("QRL_NB_SEEDS", "2"))
OUT = Path(os.environ.get("QRL_NB_OUT", str(ROOT / "runs" / "notebook-cartpole")))'''),
    new_code_cell('''\
import json
import subprocess
import sys

from IPython.display import Image, display

from qrl.train.plots import plot_run
from qrl.train.runs import FINISHED, INTERRUPTED, run_status'''),
    new_markdown_cell("""\
Train (skipped if `OUT` already holds a finished run, resumed if it was interrupted).
The seeds are vmapped in one process."""),
    new_code_cell('''\
status = run_status(OUT)
if status == FINISHED:
    print(f"{OUT} is finished already")
else:
    if status == INTERRUPTED:
        cmd = [sys.executable, "-m", "experiments.cartpole", "--resume", str(OUT)]
    else:
        cmd = [sys.executable, "-m", "experiments.cartpole", "--variant", VARIANT,
               "--seeds", str(SEEDS), "--steps", str(STEPS), "--out", str(OUT)]
    print(" ".join(cmd))
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    print(proc.stdout[-2000:], proc.stderr[-2000:])
    proc.check_returncode()
print(json.dumps(json.loads((OUT / "results.json").read_text()), indent=1)[:1500])'''),
    new_code_cell('''\
smooth = max(1, min(20, STEPS // 2000))
png = plot_run(OUT, smooth=smooth)
display(Image(filename=str(png)))'''),
]

REPRODUCE = [
    new_markdown_cell("""\
# 03 · Reproduce the paper's figures from a sweep

Run the protocol first (see `docs/protocol.md`), e.g.
`python -m experiments.sweep --protocol paper --out runs/paper`, then point `QRL_NB_RUNS` at
the folder (default `runs/`). Whatever subset of runs exists is drawn; the rest is listed."""),
    new_code_cell(ROOT_CELL + '''
RUNS = Path(os.environ.get("QRL_NB_RUNS", str(ROOT / "runs")))
FIGURES = Path(os.environ.get("QRL_NB_FIGURES", str(ROOT / "figures")))'''),
    new_code_cell('''\
from IPython.display import Image, display

from experiments.figures import format_report, make_figures
from qrl.sweep.plan import estimate_hours, format_estimate, make_plan
from qrl.train.runs import find_runs'''),
    new_markdown_cell("## The run folders found"),
    new_code_cell('''\
runs = find_runs(RUNS)
print(f"{len(runs)} run folders under {RUNS}")
for run in runs:
    print(f"{run.label:<28} {run.status:<12} {len(run.metrics)} seeds, "
          f"{run.frames:>12,.0f} frames  {run.path}")'''),
    new_markdown_cell("## The figures"),
    new_code_cell('''\
report = make_figures(RUNS, FIGURES, smooth=int(os.environ.get("QRL_NB_SMOOTH", "100")))
print("\\n".join(format_report(report)))
for png in report.written:
    display(Image(filename=str(png)))'''),
    new_markdown_cell("""\
## What the full protocol would cost

Device-hours for the paper's 26 jobs at the throughput the runs above measured (per-seed
frames per second; jobs with no measured run of the same variant and game are listed)."""),
    new_code_cell('''\
print("\\n".join(format_estimate(estimate_hours(make_plan("paper", extras=True), runs))))'''),
]


NOTEBOOKS = {"01_circuits.ipynb": CIRCUITS, "02_cartpole.ipynb": CARTPOLE,
             "03_reproduce.ipynb": REPRODUCE}


def write(name: str, cells: list, folder: Path = HERE) -> Path:
    """One notebook for the python3 kernel, outputs empty."""
    nb = new_notebook(cells=cells, metadata={
        "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
        "language_info": {"name": "python"},
    })
    for i, cell in enumerate(nb.cells):
        cell.id = f"{Path(name).stem[:2]}-{i:02d}"  # stable ids: rebuilding changes nothing
    path = folder / name
    nbformat.validate(nb)
    path.write_text(nbformat.writes(nb) + "\n")
    return path


def main() -> None:
    """Write the three notebooks next to this script."""
    for name, cells in NOTEBOOKS.items():
        print(write(name, cells))


if __name__ == "__main__":
    main()
