"""Variance of d<Z_0>/d(theta) over random parameters, per qubit count (barren plateaus).

Families: "mcclean" (McClean et al. 2018 random circuits, `qrl.studies.mcclean`), and the hybrid
model's circuits: "paper" and "released" with the D output (<Z_0> after the trainable layers),
"paper_pooled" (the paper's Q output for 4 actions: <Z_0> after the pooling stages).  Hybrid
circuits draw every encoder input and weight uniform(0, 2pi), the released code's weight init
(the encoder's outputs are linear and unbounded, so no range is canonical).  The parameter is
the first trainable weight (`param="first"`) or every trainable weight, variances averaged
(`param="all"`); for McClean circuits the trainable weights are the random angles theta.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from qrl.quantum import DIFF_METHODS, build_circuit, compile_circuit
from qrl.quantum.circuit import Circuit
from qrl.quantum.circuit.architectures import QUBIT_RANGE
from qrl.studies.mcclean import (
    check_mcclean,
    mcclean_circuit,
    mcclean_params,
    sample_mcclean,
    theta_gradients,
)

FAMILIES = ("mcclean", "paper", "released", "paper_pooled")
HYBRID = {"paper": ("paper", "D"), "released": ("released", "D"), "paper_pooled": ("paper", "Q")}
HYBRID_ACTIONS = 4
PARAMS = ("first", "all")
MAX_QUBITS = 20
AUTO_DEPTH_SLOPE, AUTO_DEPTH_OFFSET = 12, 10
CHUNK_AMPLITUDES = 2**17  # amplitudes per gradient call: ~1 MB of state stays in cache
FAST_COMPILE = {"xla_backend_optimization_level": 0}  # for cells whose run time is small


def z0_circuit(circuit: Circuit) -> Circuit:
    """The same gates with every parameter an input (per sample) and the one readout <Z_0>."""
    return Circuit(circuit.n_qubits, circuit.layers, circuit.n_params, 0, ((0,),),
                   circuit.name + "-z0")


def hybrid_exists(family: str, n_qubits: int) -> bool:
    """Whether the hybrid family has a circuit at this qubit count."""
    lo, hi = QUBIT_RANGE
    return family == "mcclean" or lo <= n_qubits <= hi


def depth_for(n_qubits: int) -> int:
    """McClean layers enough for Var to be within ~10% of its 2-design limit (measured)."""
    return AUTO_DEPTH_SLOPE * n_qubits + AUTO_DEPTH_OFFSET


def resolve_depth(depth: int | str, n_qubits: int) -> int:
    """A McClean depth: the number given, or depth_for(n) for "auto"."""
    return depth_for(n_qubits) if depth == "auto" else int(depth)


def check_study(families: Sequence[str], qubits: Sequence[int], samples: int, depth: int | str,
                param: str, diff: str = "adjoint", n_boot: int = 200) -> None:
    """One-line ValueErrors for bad study settings."""
    for f in families:
        if f not in FAMILIES:
            raise ValueError(f"unknown family {f!r}; valid: {', '.join(FAMILIES)}")
    if not families:
        raise ValueError("give at least one family")
    if not qubits:
        raise ValueError("give at least one qubit count")
    for n in qubits:
        if not 1 <= n <= MAX_QUBITS:
            raise ValueError(f"qubit counts must be in 1..{MAX_QUBITS}, got {n}")
    if not any(hybrid_exists(f, n) for f in families for n in qubits):
        lo, hi = QUBIT_RANGE
        raise ValueError(f"nothing to run: the hybrid circuits exist for {lo}..{hi} qubits, "
                         f"got {list(qubits)}; add qubit counts or the mcclean family")
    if samples < 2:
        raise ValueError(f"a variance needs at least 2 samples, got {samples}")
    if depth != "auto":
        if not isinstance(depth, int | np.integer):
            raise ValueError(f"depth must be a layer count or 'auto', got {depth!r}")
        check_mcclean(1, int(depth))
    if param not in PARAMS:
        raise ValueError(f"unknown param {param!r}; valid: {', '.join(PARAMS)}")
    if diff not in DIFF_METHODS:
        raise ValueError(f"unknown diff {diff!r}; valid: {', '.join(DIFF_METHODS)}")
    if n_boot < 2:
        raise ValueError(f"the bootstrap needs at least 2 resamples, got {n_boot}")


def gradient_function(circuit: Circuit, diff: str = "adjoint") -> Callable:
    """jit(params[B, n_params] -> d<readout 0>/d(params) [B, n_params]), one row per sample."""
    run = compile_circuit(z0_circuit(circuit), diff)
    empty = jnp.zeros((0,), jnp.float32)
    return jax.jit(jax.grad(lambda p: run(p, empty)[:, 0].sum()))


def compiled_gradient(circuit: Circuit, chunk: int, diff: str = "adjoint",
                      fast_compile: bool = False) -> Callable:
    """gradient_function compiled for [chunk, n_params]; fast_compile: ~2x faster compile."""
    shape = jax.ShapeDtypeStruct((chunk, circuit.n_params), jnp.float32)
    return gradient_function(circuit, diff).lower(shape).compile(
        FAST_COMPILE if fast_compile else None)


def worth_optimising(family: str, n_qubits: int) -> bool:
    """Whether a cell runs long enough to repay XLA's full backend optimisation."""
    return family == "mcclean" and n_qubits > 8


def batched(fn: Callable, params: jnp.ndarray, chunk: int) -> np.ndarray:
    """fn over rows of `params` in equal chunks (the last one padded), concatenated."""
    n = params.shape[0]
    chunk = max(1, min(chunk, n))
    pad = -n % chunk
    if pad:
        params = jnp.concatenate([params, jnp.repeat(params[-1:], pad, axis=0)])
    outs = [np.asarray(fn(params[i:i + chunk])) for i in range(0, params.shape[0], chunk)]
    return np.concatenate(outs)[:n]


def chunk_for(n_qubits: int, samples: int) -> int:
    """Samples per gradient call: at most CHUNK_AMPLITUDES amplitudes, chunks of equal size."""
    most = max(1, CHUNK_AMPLITUDES >> n_qubits)
    calls = -(-samples // most)
    return -(-samples // calls)


def hybrid_circuit(family: str, n_qubits: int) -> Circuit:
    """The hybrid model's circuit for a family ("paper", "released" or "paper_pooled")."""
    arch, output = HYBRID[family]
    return build_circuit(arch, n_qubits, HYBRID_ACTIONS, output)


def sample_gradients(family: str, n_qubits: int, samples: int, key: jax.Array, depth: int = 100,
                     param: str = "first", diff: str = "adjoint") -> np.ndarray:
    """Per-sample gradients [samples, K] of <Z_0> w.r.t. the studied parameter(s)."""
    chunk = chunk_for(n_qubits, samples)
    fast = not worth_optimising(family, n_qubits)
    if family == "mcclean":
        circuit = mcclean_circuit(n_qubits, depth)
        axes, angles = sample_mcclean(key, samples, n_qubits, depth)
        fn = compiled_gradient(circuit, chunk, diff, fast)
        grads = batched(fn, mcclean_params(axes, angles), chunk)
        theta = np.asarray(theta_gradients(jnp.asarray(grads), axes)).reshape(samples, -1)
        return theta[:, :1] if param == "first" else theta
    circuit = hybrid_circuit(family, n_qubits)
    params = jax.random.uniform(key, (samples, circuit.n_params), jnp.float32, 0.0, 2 * jnp.pi)
    fn = compiled_gradient(circuit, chunk, diff, fast)
    grads = batched(fn, params, chunk)[:, circuit.n_inputs:]
    return grads[:, :1] if param == "first" else grads


def mean_variance(grads: np.ndarray) -> float:
    """The sample variance (ddof 1) of each column, averaged over columns."""
    return float(np.mean(np.var(grads, axis=0, ddof=1)))


def variance_estimate(grads: np.ndarray, n_boot: int = 200, seed: int = 0) -> tuple[float, float]:
    """(mean over columns of the sample variance, its bootstrap standard error over samples)."""
    grads = np.asarray(grads, np.float64)
    if grads.ndim != 2 or grads.shape[0] < 2:
        raise ValueError(f"gradients must be [samples >= 2, params], got {grads.shape}")
    rng = np.random.default_rng(seed)
    n = grads.shape[0]
    boots = [mean_variance(grads[rng.integers(0, n, n)]) for _ in range(n_boot)]
    return mean_variance(grads), float(np.std(boots, ddof=1))


def fit_log2_slope(qubits: Sequence[float], variance: Sequence[float],
                   stderr: Sequence[float] | None) -> dict:
    """Weighted least squares of log2(variance) = intercept + slope * qubits (equal weights
    when `stderr` is None).

    Errors on log2 var are stderr / (var ln 2).  The slope's standard error is the formal one,
    inflated by sqrt(reduced chi^2) when that exceeds 1 (scatter beyond the stated errors).
    """
    x = np.asarray(qubits, np.float64)
    v = np.asarray(variance, np.float64)
    s = v / np.log(2) if stderr is None else np.asarray(stderr, np.float64)  # weights 1
    if x.size < 2 or np.unique(x).size < 2:
        raise ValueError(f"a slope needs at least 2 distinct qubit counts, got {x.tolist()}")
    if np.any(v <= 0) or np.any(s <= 0):
        raise ValueError("variances and standard errors must be positive to fit log2(variance)")
    y = np.log2(v)
    w = (v * np.log(2) / s) ** 2
    design = np.stack([np.ones_like(x), x], axis=1)
    cov = np.linalg.inv(design.T @ (w[:, None] * design))
    beta = cov @ design.T @ (w * y)
    dof = x.size - 2
    chi2 = float(np.sum(w * (y - design @ beta) ** 2))
    chi2_red = chi2 / dof if dof > 0 else float("nan")
    inflate = np.sqrt(max(1.0, chi2_red)) if dof > 0 else 1.0
    return {"slope": float(beta[1]), "slope_se": float(np.sqrt(cov[1, 1]) * inflate),
            "intercept": float(beta[0]), "intercept_se": float(np.sqrt(cov[0, 0]) * inflate),
            "chi2_red": chi2_red, "dof": dof, "qubits": [int(q) for q in x]}


def two_design_variance(n_qubits: int | np.ndarray, param: str = "first") -> np.ndarray:
    """Var of d<Z_0>/d(theta) when the circuit after (and, for "all", before) theta is Haar.

    "first": theta acts right after RY(pi/4) (a product state) at a random axis, so
    Var = d (1 - <P>^2 averaged over P = X, Y, Z) / (2 (d^2 - 1)) = d / (3 (d^2 - 1)), d = 2^n.
    "all": both sides Haar (a parameter deep inside), Var = d^2 / (2 (d^2 - 1) (d + 1)).
    """
    d = 2.0 ** np.asarray(n_qubits, np.float64)
    if param == "first":
        return d / (3 * (d**2 - 1))
    return d**2 / (2 * (d**2 - 1) * (d + 1))


def family_key(seed: int, family: str, n_qubits: int, depth: int = 0) -> jax.Array:
    """The PRNG key of one (family, qubits, depth) cell, independent of which others run."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed), FAMILIES.index(family))
    return jax.random.fold_in(jax.random.fold_in(key, n_qubits), depth)


def run_study(families: Sequence[str], qubits: Sequence[int], samples: int,
              depth: int | str = "auto",
              param: str = "first", seed: int = 0, diff: str = "adjoint", n_boot: int = 200,
              progress: bool = True, log: Callable[[str], None] | None = None) -> list[dict]:
    """One row per (family, qubits): variance, standard error, samples, timing."""
    check_study(families, qubits, samples, depth, param, diff, n_boot)
    say = log or tqdm.write
    cells = []
    for f in families:
        skipped = [n for n in qubits if not hybrid_exists(f, n)]
        if skipped:
            lo, hi = QUBIT_RANGE
            say(f"skipping {f} at {skipped} qubits: hybrid circuits exist for {lo}..{hi} qubits")
        cells += [(f, n) for n in qubits if hybrid_exists(f, n)]
    rows = []
    bar = tqdm(cells, desc="gradient variance", disable=not progress, unit="cell")
    for f, n in bar:
        bar.set_postfix_str(f"{f} {n}q")
        start = time.perf_counter()
        cell_depth = resolve_depth(depth, n) if f == "mcclean" else 0
        grads = sample_gradients(f, n, samples, family_key(seed, f, n, cell_depth), cell_depth,
                                 param, diff)
        var, se = variance_estimate(grads, n_boot, seed)
        rows.append({"family": f, "qubits": n, "variance": var, "stderr": se,
                     "samples": samples, "param": param, "n_params": grads.shape[1],
                     "depth": cell_depth if f == "mcclean" else None,
                     "seconds": round(time.perf_counter() - start, 3)})
    return rows


def depth_sweep(qubits: Sequence[int], depths: Sequence[int], samples: int,
                param: str = "first", seed: int = 0, n_boot: int = 200,
                progress: bool = True) -> list[dict]:
    """McClean variance per (qubits, depth), with the 2-design limit and the ratio to it."""
    check_study(["mcclean"], qubits, samples, min(depths, default=0), param, "adjoint", n_boot)
    cells = [(n, d) for n in qubits for d in depths]
    rows = []
    for n, d in tqdm(cells, desc="depth sweep", disable=not progress, unit="cell"):
        grads = sample_gradients("mcclean", n, samples, family_key(seed, "mcclean", n, d), d,
                                 param)
        var, se = variance_estimate(grads, n_boot, seed)
        limit = float(two_design_variance(n, param))
        rows.append({"family": "mcclean", "qubits": n, "depth": d, "variance": var,
                     "stderr": se, "two_design": limit, "ratio": var / limit,
                     "samples": samples, "param": param})
    return rows


def fit_families(rows: Sequence[dict]) -> dict[str, dict]:
    """The log2-variance slope of each family with at least 2 qubit counts."""
    fits = {}
    for f in dict.fromkeys(r["family"] for r in rows):
        mine = [r for r in rows if r["family"] == f]
        if len({r["qubits"] for r in mine}) >= 2:
            fits[f] = fit_log2_slope([r["qubits"] for r in mine], [r["variance"] for r in mine],
                                     [r["stderr"] for r in mine])
    return fits
