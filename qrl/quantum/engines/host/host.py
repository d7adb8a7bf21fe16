"""The "host" engine: circuits simulated by compiled CPU loops (host_kernels.py); auto's
CPU adjoint up to 16 qubits (registry.HOST_UP_TO_QUBITS).

XLA's CPU code for a few-qubit circuit is a long tail of tiny kernels (issue 15). Here JAX
only gathers the gates' angles (per sample for layers that read inputs, once per problem for
weight-only layers) and takes their cos/sin; the rest runs as two numba-compiled XLA FFI
handlers (host_ffi.py) with the batch on the vector lanes: the layers of single-qubit gates
and CNOTs become 2x2 ops (merged per qubit) and amplitude permutations (qubitwise.py), the
other layers fused 4x4 pair ops (fusion.py: e.g. the QCNN's), every op's matrix built on the
host from its gates' cos/sin (a weight-only op's once per problem), and the backward pass
returns d/d(angle) of every gate directly. Its measurements: benchmarks/README.md, "host".

A call large enough to pay for a thread (host_ffi.THREAD_WORK) runs on host_threads()
threads of its own: vmapped problems split between them, or one problem's samples; every
sample's numbers, and every sum over samples, are the same as on one thread, bit for bit
(benchmarks/README.md, "host": up to 1.5-1.8x at 15 qubits x 32 on this machine's two
cores, nothing when its second core is taken).

CPU only. It holds, per sample, the final state for the backward pass (2 x 2^n reals) and
the gates' cos/sin; the sweep holds two states per sample plus each op's matrices for the
batch (flat in the state's depth: nothing per op is kept across the sweep but the
matrices, which are O(ops x batch) like the inputs). The handlers compile on first use
(numba, minutes per precision on a small CPU) and load from numba's cache afterwards.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from qrl.errors import ConfigError
from qrl.quantum.circuit import Circuit
from qrl.quantum.circuit.gates import PAULI
from qrl.quantum.engines.options import EngineOptions
from qrl.quantum.engines.qubitwise import compile_layer
from qrl.quantum.plan import layer_angle, make_plan, readout_signs

U2, U4, PERM = 0, 1, 2  # host_kernels' op kinds (not imported: that module loads numba)
_PAULIS = np.stack([PAULI[k] for k in "xyz"]).astype(complex)  # host_kernels' ids 0, 1, 2


@dataclass(frozen=True, eq=False)
class HostLayer:
    """One layer: the size of its ops' matrices and whether it reads inputs."""

    k: int                 # 2 (qubitwise ops) or 4 (fused pair ops)
    sample: bool           # reads inputs: one set of matrices per sample


@dataclass(frozen=True, eq=False)
class HostPlan:
    """A circuit as a static program of ops over two matrix tables and permutations; each
    op's matrix is the product of member gates whose angles are rows of one angle table."""

    n_qubits: int
    n_inputs: int
    layers: tuple[HostLayer, ...]
    plans: tuple  # the LayerPlan per layer (slots and scales, for layer_angle)
    program: np.ndarray  # [n_ops, 4] (kind, qubit a, qubit b, table index)
    perms: np.ndarray    # [P, 2^n]
    signs: np.ndarray    # [2^n, R]
    members: np.ndarray  # [N2, K] each 2x2 op's gates as rows of the angle table (-1 pads)
    gate_a: np.ndarray   # [N2, K] angle multiplier of each member gate
    gate_b: np.ndarray   # [N2, K] phase multiplier
    gate_p: np.ndarray   # [N2, K] Pauli: 0, 1, 2 for X, Y, Z
    members4: np.ndarray  # [N4, K4] each 4x4 op's gates: angle rows, -2 constant, -1 pads
    gens4: np.ndarray     # [N4, K4, 4, 4] complex: Pauli string (or constant) in the frame
    gate_a4: np.ndarray   # [N4, K4]
    gate_b4: np.ndarray   # [N4, K4]
    sample_rows: int     # angle rows [0, sample_rows) are per sample, the rest shared


def make_host_plan(circuit: Circuit, fuse: bool = True) -> HostPlan:
    """Compile the circuit into host ops: qubitwise 2x2 ops and permutations for layers of
    single-qubit gates and CNOTs, fused 4x4 pair ops for the others."""
    n = max(circuit.n_qubits, 2)
    plan = make_plan(circuit, fuse)
    layers, rows, perms, u_rows, u4_rows = [], [], [], [], []
    counts = {U2: 0, U4: 0}
    n_rows = {True: 0, False: 0}  # angle rows of per-sample and of shared (weight) layers
    for layer, lp in zip(circuit.layers, plan.layers, strict=True):
        ql = compile_layer(layer, n) if circuit.n_qubits >= 2 else None
        sample = lp.reads_inputs(circuit.n_inputs)
        if ql is not None:
            kind = U2
            kinds = [kind if kd == "u" else PERM for kd in ql.kinds]
            pairs = [(q, 0) for q in ql.qubit]
        else:
            kind = U4
            kinds = [kind] * lp.fused.n_ops
            pairs = list(lp.fused.qubits)
        perm_index = {}
        for o, kd in enumerate(kinds):
            if kd == PERM:
                perm_index[o] = len(perms)
                perms.append(ql.perms[o])
        for _ in range(lp.slots.shape[0]):
            u = 0
            for o, kd in enumerate(kinds):
                if kd == PERM:
                    rows.append((PERM, 0, 0, perm_index[o]))
                    continue
                rows.append((kd, *pairs[o], counts[kd]))
                counts[kd] += 1
                if kd == U2:
                    gates = [int(g) for g in ql.members[u] if g < len(ql.a)]
                    u_rows.append([(sample, n_rows[sample] + g, ql.a[g], ql.b[g],
                                    int(np.argmax(np.abs(ql.pauli[g] - _PAULIS).sum((1, 2)) == 0)))
                                   for g in gates])
                    u += 1
                else:
                    f = lp.fused
                    u4_rows.append([(sample, None if f.constant[g] else
                                     n_rows[sample] + int(f.angle_index[g]), f.a[g], f.b[g],
                                     f.generator[g])
                                    for g in f.members[o] if g < len(f.a)])
            n_rows[sample] += lp.slots.shape[1]
        layers.append(HostLayer(2 if kind == U2 else 4, sample))
    program = np.asarray(rows, np.int64).reshape(-1, 4)
    perm_arr = (np.stack(perms) if perms else np.zeros((0, 2**n))).astype(np.int64)

    def row_of(sample: bool, row: int | None) -> int:
        if row is None:
            return -2
        return row if sample else n_rows[True] + row  # shared rows after the others

    width = max([len(r) for r in u_rows], default=1)
    members = np.full((len(u_rows), width), -1, np.int64)
    ga, gb = np.zeros(members.shape), np.zeros(members.shape)
    gp = np.zeros(members.shape, np.int64)
    for t, r in enumerate(u_rows):
        for j, (sample, row, a, b, p) in enumerate(r):
            members[t, j], ga[t, j], gb[t, j], gp[t, j] = row_of(sample, row), a, b, p
    width4 = max([len(r) for r in u4_rows], default=1)
    members4 = np.full((len(u4_rows), width4), -1, np.int64)
    ga4, gb4 = np.zeros(members4.shape), np.zeros(members4.shape)
    gens4 = np.broadcast_to(np.eye(4, dtype=complex), (*members4.shape, 4, 4)).copy()  # pads
    for t, r in enumerate(u4_rows):
        for j, (sample, row, a, b, gen) in enumerate(r):
            members4[t, j], ga4[t, j], gb4[t, j] = row_of(sample, row), a, b
            gens4[t, j] = gen
    return HostPlan(n, circuit.n_inputs, tuple(layers), plan.layers, program, perm_arr,
                    readout_signs(n, circuit.readouts), members, ga, gb, gp, members4,
                    gens4, ga4, gb4, n_rows[True])


def _angle_tables(hp: HostPlan, inputs: jnp.ndarray, weights: jnp.ndarray, real):
    """The gates' angles, per sample [As, B] and shared [Ah] (every matrix is built on the
    host from them)."""
    batch = inputs.shape[0]
    sample, shared = [], []
    for hl, lp in zip(hp.layers, hp.plans, strict=True):
        if lp.slots.size == 0:
            continue
        if hl.sample:
            a = jax.vmap(lambda i, lp=lp: layer_angle(lp, hp.n_inputs, i, weights))(inputs)
            sample.append(a.reshape(batch, -1).T)
        else:
            shared.append(layer_angle(lp, hp.n_inputs, None, weights).reshape(-1))
    theta_s = jnp.concatenate(sample, 0) if sample else jnp.zeros((0, batch), real)
    theta_h = jnp.concatenate(shared, 0) if shared else jnp.zeros((0,), real)
    return theta_s.astype(real), theta_h.astype(real)


def _row_multipliers(hp: HostPlan, which: int) -> np.ndarray:
    """Per angle row: a / 2 (which=0) or b (which=1) of the gate reading it."""
    n_rows = max(int(hp.members.max(initial=-1)), int(hp.members4.max(initial=-1))) + 1
    out = np.zeros(n_rows)
    for members, a, b in ((hp.members, hp.gate_a, hp.gate_b),
                          (hp.members4, hp.gate_a4, hp.gate_b4)):
        vals = a / 2 if which == 0 else b
        ok = members >= 0
        out[members[ok]] = vals[ok]
    return out


def _shared(members: np.ndarray, sample_rows: int) -> np.ndarray:
    """[N] 1 where an op reads only shared (weight) angle rows (or none)."""
    return np.asarray([bool((r[r >= 0] >= sample_rows).all()) for r in members],
                      np.int64).reshape(-1)


def shared_ops(hp: HostPlan) -> tuple[np.ndarray, np.ndarray]:
    """[N2], [N4]: 1 where a 2x2 (4x4) op reads only shared (weight) angle rows: its matrix
    is the same for every sample of a problem, so the handlers build it, and take its
    angle gradients, once per problem."""
    return _shared(hp.members, hp.sample_rows), _shared(hp.members4, hp.sample_rows)


def monomial(mats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[..., 4, 4] matrices with one nonzero per row (Pauli strings, CNOT, CZ) as the column
    of each row's entry [..., 4] and its value [..., 2, 4] (re, im)."""
    nonzero = np.abs(mats) > 1e-12
    if not (nonzero.sum(-1) == 1).all():
        raise ValueError("host engine: a fused gate's matrix is not monomial (one entry "
                         "per row); use --engine pairs for this circuit")
    cols = nonzero.argmax(-1)
    v = np.take_along_axis(mats, cols[..., None], -1)[..., 0]
    return cols, np.stack([v.real, v.imag], axis=-2)


def static_operands(hp: HostPlan, real, threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The plan as the handlers' two static operands (host_ffi's layout); `threads`: how
    many threads a call may split its problems or samples over."""
    n2, kmax = hp.members.shape
    n4, k4 = hp.members4.shape
    sh2, sh4 = shared_ops(hp)
    cols, vals = monomial(hp.gens4)
    ints = np.concatenate([
        [hp.n_qubits, hp.program.shape[0], hp.perms.shape[0], n2, kmax, n4, k4, threads],
        hp.program.reshape(-1), hp.perms.reshape(-1), hp.members.reshape(-1),
        hp.gate_p.reshape(-1), sh2, hp.members4.reshape(-1), cols.reshape(-1),
        sh4]).astype(np.int32)
    reals = np.concatenate([hp.signs.reshape(-1), hp.gate_a.reshape(-1),
                            hp.gate_b.reshape(-1), vals.reshape(-1),
                            hp.gate_a4.reshape(-1), hp.gate_b4.reshape(-1)]).astype(real)
    return ints, reals


_REGISTERED: set[str] = set()


def _compiled(real) -> None:
    """Compile (or load from numba's cache) both handlers of a dtype; a compile that takes
    more than a few seconds says on stderr what it is doing and, when done, how long it took
    (a cold compile is minutes on a small CPU; later processes load the cache in seconds)."""
    from qrl.quantum.engines.host import host_ffi

    key = np.dtype(real).name
    if key in _WARMED:
        return
    where = getattr(host_ffi, "cache_folder", None)
    place = f"cached in {where()}" if callable(where) else "cached by numba"
    start = time.perf_counter()
    said = threading.Event()

    def say() -> None:
        said.set()
        print(f"compiling the host circuit engine ({key}; numba, once per machine; {place}) "
              "...", file=sys.stderr, flush=True)

    timer = threading.Timer(SAY_AFTER_S, say)
    timer.start()
    try:
        for kind in ("forward", "backward"):
            host_ffi.handler(kind, real)
    finally:
        timer.cancel()
    if said.is_set():
        print(f"compiling the host circuit engine ... done in {time.perf_counter() - start:.0f} s",
              file=sys.stderr, flush=True)
    _WARMED.add(key)


_WARMED: set[str] = set()
SAY_AFTER_S = 15.0  # longer than a cache load, even on a loaded box (no message then)


def _target(kind: str, real) -> str:
    """The FFI target's name, registered with XLA on first use."""
    from qrl.quantum.engines.host.host_ffi import handler

    _compiled(real)
    name, address = handler(kind, real)
    if name not in _REGISTERED:
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(address), platform="cpu")
        _REGISTERED.add(name)
    return name


def host_threads() -> int:
    """How many threads a host call may use: QRL_HOST_THREADS where set (1 keeps every call
    on XLA's thread), else this process's CPUs, at most 8. A call splits its vmapped
    problems (or, for one problem, its samples) over them only where it is large enough
    (host_ffi.THREAD_WORK); the numbers do not depend on the split."""
    said = os.environ.get("QRL_HOST_THREADS")
    if said is None:
        return max(1, min(8, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                          else os.cpu_count() or 1))
    if not said.isdigit() or int(said) < 1:
        raise ConfigError(f"QRL_HOST_THREADS={said!r}: use a whole number >= 1 (1: no "
                          "threads of the host engine's own)")
    return int(said)


def host_readouts(circuit: Circuit, dtype, fuse: bool = True,
                  threads: int | None = None) -> Callable:
    """(inputs[B, n_in], weights[n_w]) -> readouts[B, R], adjoint gradient on the host;
    `threads` as host_threads() (its default)."""
    hp = make_host_plan(circuit, fuse)
    real = jnp.zeros((), dtype).real.dtype
    ints, reals = static_operands(hp, real, host_threads() if threads is None else threads)
    d, n_r = 2**hp.n_qubits, hp.signs.shape[1]
    a_half, b_phase = (_row_multipliers(hp, i) for i in (0, 1))
    n_s = hp.sample_rows

    def trig(theta: jnp.ndarray, rows: slice) -> jnp.ndarray:
        """[4, rows, cols]: cos, sin of a theta / 2 and of b theta (power gates' phase)."""
        a, b = a_half[rows], b_phase[rows]
        half = theta * jnp.asarray(a, real)[:, None]
        phased = np.flatnonzero(b)
        pc, ps = jnp.ones_like(theta), jnp.zeros_like(theta)
        if phased.size:  # XLA's CPU sin/cos are not free: only where there is a phase
            phase = theta[phased] * jnp.asarray(b[phased], real)[:, None]
            pc, ps = pc.at[phased].set(jnp.cos(phase)), ps.at[phased].set(jnp.sin(phase))
        return jnp.stack([jnp.cos(half), jnp.sin(half), pc, ps])

    fwd_name, bwd_name = _target("forward", real), _target("backward", real)

    @jax.custom_vjp
    def readouts(theta_s, theta_h):
        return _fwd(theta_s, theta_h)[0]

    def _fwd(theta_s, theta_h):
        batch = theta_s.shape[-1]
        trig_s = trig(theta_s, slice(0, n_s))
        trig_h = trig(theta_h[:, None], slice(n_s, None))[..., 0]  # [4, Ah]: once per problem
        out, psi = jax.ffi.ffi_call(
            fwd_name, (jax.ShapeDtypeStruct((batch, n_r), real),
                       jax.ShapeDtypeStruct((2, d, batch), real)),
            vmap_method="broadcast_all")(ints, reals, trig_s, trig_h)
        return out, (trig_s, trig_h, psi)

    def _bwd(res, ct):
        trig_s, trig_h, psi = res
        dtheta_s, dtheta_h = jax.ffi.ffi_call(
            bwd_name, (jax.ShapeDtypeStruct(trig_s.shape[1:], real),
                       jax.ShapeDtypeStruct(trig_h.shape[1:], real)),
            vmap_method="broadcast_all")(ints, reals, trig_s, trig_h, psi, ct.astype(real))
        return dtheta_s, dtheta_h

    readouts.defvjp(_fwd, _bwd)

    def run(inputs: jnp.ndarray, weights: jnp.ndarray) -> jnp.ndarray:
        return readouts(*_angle_tables(hp, inputs, weights, real))

    return run


def build_host(circuit: Circuit, diff: str, dtype, options: EngineOptions) -> Callable:
    """The host engine's batched readouts (the registry allows only the adjoint)."""
    return host_readouts(circuit, dtype, options.fuse)


def host_available() -> None:
    """A ConfigError where this jax's XLA FFI is not the one the handlers read."""
    from qrl.quantum.engines.host import host_ffi

    host_ffi.check_ffi()
