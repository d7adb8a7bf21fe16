"""The opt-in "host" engine (numba loops through a callback) against Cirq and against the
statevector engine with jax.grad: readouts and adjoint gradients, inputs and weights, one
problem and seeds vmapped, both architectures and outputs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.errors import ConfigError
from qrl.quantum import build_circuit
from qrl.quantum.engines.readouts import batched_readouts

from conftest import cirq_reference

CASES = [("paper", 4, 4, "Q"), ("paper", 5, 2, "D"), ("released", 5, 4, "Q"),
         ("released", 6, 4, "D"), ("paper", 7, 4, "Q"), ("paper", 10, 4, "Q"),
         pytest.param("released", 16, 6, "Q", marks=pytest.mark.slow)]
# auto runs host on the CPU up to registry.HOST_UP_TO_QUBITS: the largest case is that size


def values(circuit, lead, seed):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.uniform(-np.pi, np.pi, (*lead, 3, circuit.n_inputs)), jnp.float32),
            jnp.asarray(rng.uniform(0, 2 * np.pi, (*lead[:1], circuit.n_weights)), jnp.float32))


@pytest.mark.parametrize("arch,n,actions,output", CASES)
def test_readouts_match_cirq(arch, n, actions, output):
    circuit = build_circuit(arch, n, actions, output)
    inputs, weights = values(circuit, (), seed=n)
    out = np.asarray(jax.jit(batched_readouts(circuit, "adjoint", jnp.complex64, True,
                                              "host"))(inputs, weights))
    for b in range(inputs.shape[0]):
        _, ref = cirq_reference(circuit, np.asarray(inputs[b]), np.asarray(weights))
        np.testing.assert_allclose(out[b], ref, atol=1e-4)


@pytest.mark.parametrize("arch,n,actions,output", [  # the released cases: CI time
    CASES[1], *(pytest.param(*c, marks=pytest.mark.slow) for c in CASES[2:4]), CASES[5]])
def test_gradients_match_backprop_under_vmap(arch, n, actions, output):
    """Two seeds vmapped (the training loops' layout): the host adjoint's gradient of a
    weighted sum of readouts equals jax.grad through the pairs engine, per seed."""
    circuit = build_circuit(arch, n, actions, output)
    inputs, weights = values(circuit, (2,), seed=n + 1)
    ct = jnp.asarray(np.random.default_rng(2).normal(size=(2, 3, circuit.n_readouts)),
                     jnp.float32)

    def grads(method, diff):
        f = batched_readouts(circuit, diff, jnp.complex64, True, method)
        loss = lambda i, w, c: (f(i, w) * c).sum()  # noqa: E731
        return jax.jit(jax.vmap(jax.grad(loss, argnums=(0, 1))))(inputs, weights, ct)

    ref, got = grads("pairs", "backprop"), grads("host", "adjoint")
    for r, g in zip(ref, got, strict=True):
        np.testing.assert_allclose(np.asarray(g), np.asarray(r), atol=2e-4,
                                   rtol=1e-4)
    assert float(jnp.abs(ref[1]).max()) > 1e-2  # the check is not vacuous


def test_the_cirq_cases_reach_the_largest_size_auto_runs_host_for():
    from qrl.quantum.engines.registry import HOST_UP_TO_QUBITS

    sizes = [c.values[1] if hasattr(c, "values") else c[1] for c in CASES]
    assert max(sizes) == HOST_UP_TO_QUBITS


def test_host_refuses_other_diffs():
    circuit = build_circuit("paper", 4, 4, "Q")
    with pytest.raises(ConfigError, match="does not compute diff 'backprop'"):
        batched_readouts(circuit, "backprop", jnp.complex64, True, "host")


@pytest.mark.slow  # the float64 handlers compile on first use (minutes on 2 cores)
@pytest.mark.parametrize("n", [5, 10, 16])  # 16: the largest size auto gives host
def test_complex128_matches_cirq_and_backprop(n):
    with jax.enable_x64(True):
        circuit = build_circuit("released", n, 4, "D")
        rng = np.random.default_rng(5)
        inputs = jnp.asarray(rng.uniform(-np.pi, np.pi, (2, circuit.n_inputs)))
        weights = jnp.asarray(rng.uniform(0, 2 * np.pi, circuit.n_weights))
        host = batched_readouts(circuit, "adjoint", jnp.complex128, True, "host")
        out = np.asarray(jax.jit(host)(inputs, weights))
        for b in range(2):
            _, ref = cirq_reference(circuit, np.asarray(inputs[b]), np.asarray(weights))
            np.testing.assert_allclose(out[b], ref, atol=1e-9)
        c = jnp.asarray(rng.normal(size=circuit.n_readouts))
        pairs = batched_readouts(circuit, "backprop", jnp.complex128, True, "pairs")

        def grads(f):
            return jax.jit(jax.grad(lambda i, w: (f(i, w) @ c).sum(), argnums=(0, 1)))(
                inputs, weights)

        for r, g in zip(grads(pairs), grads(host), strict=True):
            np.testing.assert_allclose(np.asarray(g), np.asarray(r), atol=1e-9)


def test_engine_flag_reaches_the_config_and_refuses_shift_rule(tmp_path):
    """`--engine host` is saved in the run's config; with --diff parameter_shift it stops
    with one clear line and exit status 2, before training."""
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "experiments.cartpole", "--variant", "D5D", "--seeds", "1",
           "--steps", "200", "--engine", "host", "--diff", "parameter_shift",
           "--out", str(tmp_path / "x"), "--no-tensorboard"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stderr[-500:]
    assert "engine 'host' does not compute diff 'parameter_shift'" in res.stderr
    assert "Traceback" not in res.stderr


def _power_circuit():
    """Cirq power gates in qubitwise layers, a layer mixing inputs and weights with a
    two-qubit power gate and a CNOT (one per-sample fused 4x4 layer)."""
    from qrl.quantum.circuit import Block, Gate, LayerStack

    stack = LayerStack(4)
    enc = Block("enc", (Gate("x", (0,), 0), Gate("ry", (1,), 1), Gate("cnot", (0, 1)),
                        Gate("y", (2,), 2, 0.5), Gate("rz", (3,), 3), Gate("cnot", (2, 3))), 4)
    mix = Block("mix", (Gate("z", (1,), 0), Gate("rx", (2,), 1), Gate("cnot", (1, 2))), 2)
    two = Block("two", (Gate("zz", (0, 3), 0), Gate("ry", (1,), 1)), 2)
    stack.add("encoding", [(enc, "input")], repeats=2)
    stack.add("mixed", [(mix, "input"), (two, "weight")])
    stack.add("trainable", [(enc, "weight")])
    return stack.build(((0,), (1, 2), (3,)), "power-test")


def test_power_gates_and_mixed_layers_match_backprop():
    """Cirq power gates (global phase e^{i pi t / 2}) in the qubitwise layers, a layer mixing
    inputs and weights, and a two-qubit gate: the host's own matrix builder and its
    angle gradient against jax.grad through the pairs engine."""
    circuit = _power_circuit()
    rng = np.random.default_rng(7)
    inputs = jnp.asarray(rng.uniform(-2, 2, (3, circuit.n_inputs)), jnp.float32)
    weights = jnp.asarray(rng.uniform(-2, 2, circuit.n_weights), jnp.float32)
    c = jnp.asarray(rng.normal(size=circuit.n_readouts), jnp.float32)

    def run(method, diff):
        f = batched_readouts(circuit, diff, jnp.complex64, True, method)
        g = jax.jit(jax.grad(lambda i, w: (f(i, w) @ c).sum(), argnums=(0, 1)))
        return jax.jit(f)(inputs, weights), g(inputs, weights)

    (ref, ref_g), (got, got_g) = run("pairs", "backprop"), run("host", "adjoint")
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), atol=1e-5)
    for r, g in zip(ref_g, got_g, strict=True):
        np.testing.assert_allclose(np.asarray(g), np.asarray(r), atol=1e-4)


def test_handler_cache_is_dropped_when_the_kernels_change(tmp_path):
    """Numba checks a cache against the function's own file only: host_ffi's cached
    handlers embed host_kernels' loops, so an edit of host_kernels.py must drop them."""
    from qrl.quantum.engines.host.host_ffi import drop_stale_cache, kernels_digest

    digest = kernels_digest()
    cached = [tmp_path / "host_ffi.backward_f32-300.py311.nbi",
              tmp_path / "host_ffi.backward_f32-300.py311.1.nbc"]
    other = tmp_path / "unitary.op_matrices-12.py311.nbi"
    for f in [*cached, other]:
        f.write_bytes(b"x")
    assert drop_stale_cache(tmp_path, digest)  # no stamp yet: dropped, stamped
    assert not any(f.exists() for f in cached) and other.exists()
    for f in cached:
        f.write_bytes(b"x")
    assert not drop_stale_cache(tmp_path, digest)  # same kernels: kept
    assert all(f.exists() for f in cached)
    assert drop_stale_cache(tmp_path, "0" * 16)  # the kernels changed: dropped
    assert not any(f.exists() for f in cached) and other.exists()
    assert len(digest) == 16 and digest != "0" * 16



def test_kernel_arithmetic_is_plain_ieee():
    """The op loops round like numpy's float32 evaluation of the same expressions, bit
    for bit: no fused multiply-adds; a matrix shared by the samples (one loop per run of
    rows: runs of one and of two rows here) rounds as the same matrix given per sample.
    (With FMA contraction on, numba's in-process compile and its cached code rounded
    differently, so a run's numbers depended on a warm cache; plain IEEE arithmetic leaves
    the compiler nothing to choose.)"""
    from qrl.quantum.engines.host import host_kernels as hk

    rng = np.random.default_rng(3)
    n, n_s = 3, 16
    f32 = lambda *shape: rng.normal(size=shape).astype(np.float32)  # noqa: E731
    psi, lam, m2, m4 = f32(2, 2**n, n_s), f32(2, 2**n, n_s), f32(2, 2, 2, n_s), f32(2, 4, 4, n_s)
    for q, (qa, qb) in ((1, (0, 2)), (0, (0, 1)), (2, (2, 1))):
        _check_op_arithmetic(hk, psi, m2, m4, n, n_s, q, qa, qb, f32)

    qa, qb = 0, 2
    sa, sb = 1 << (n - 1 - qa), 1 << (n - 1 - qb)
    g = np.zeros((2, 4, 4, n_s), np.float32)
    hk._u4_cotangent(lam, psi, n, qa, qb, g)
    want = np.zeros_like(g)
    for i in range(2**n):
        if i & sa or i & sb:
            continue
        rows = (i, i | sb, i | sa, i | sa | sb)
        for r in range(4):
            a, b = lam[:, rows[r]]
            for c in range(4):
                p = psi[:, rows[c]]
                want[0, r, c] += a * p[0] + b * p[1]
                want[1, r, c] += a * p[1] - b * p[0]
    np.testing.assert_array_equal(g, want)


def _check_op_arithmetic(hk, psi, m2, m4, n, n_s, q, qa, qb, f32):
    """_u2, _u2_shared, _u4, _u4_shared against numpy's float32 arithmetic (both ways)."""
    def cmul(er, ei, xr, xi, conj):  # (re, im) of e x, or of conj(e) x
        return (er * xr + ei * xi, er * xi - ei * xr) if conj else (er * xr - ei * xi,
                                                                     er * xi + ei * xr)

    # a matrix shared by the samples: the same numbers per sample for the reference
    m2s, m4s = f32(2, 2, 2), f32(2, 4, 4)
    m2h = np.ascontiguousarray(np.broadcast_to(m2s[..., None], m2.shape))
    m4h = np.ascontiguousarray(np.broadcast_to(m4s[..., None], m4.shape))
    for dag in (False, True):
        s = 1 << (n - 1 - q)
        for mat in (m2, m2h):
            got = psi.copy()
            if mat is m2:
                hk._u2(got, n, q, m2, dag, np.empty((2, 4, n_s), np.float32))
            else:
                hk._u2_shared(got, n, q, m2s, dag)
            want = psi.copy()
            for h in range(0, 2**n, 2 * s):
                for j in range(h, h + s):
                    x, y = psi[:, j], psi[:, j + s]
                    for r, row in ((0, j), (1, j + s)):
                        (e0r, e0i), (e1r, e1i) = ((mat[:, 0, r], mat[:, 1, r]) if dag
                                                  else (mat[:, r, 0], mat[:, r, 1]))
                        if dag:
                            want[0, row] = e0r * x[0] + e0i * x[1] + e1r * y[0] + e1i * y[1]
                            want[1, row] = e0r * x[1] - e0i * x[0] + e1r * y[1] - e1i * y[0]
                        else:
                            want[0, row] = e0r * x[0] - e0i * x[1] + e1r * y[0] - e1i * y[1]
                            want[1, row] = e0r * x[1] + e0i * x[0] + e1r * y[1] + e1i * y[0]
            np.testing.assert_array_equal(got, want, err_msg=f"u2 dag={dag}")

        sa, sb = 1 << (n - 1 - qa), 1 << (n - 1 - qb)
        for mat in (m4, m4h):
            got = psi.copy()
            if mat is m4:
                hk._u4(got, n, qa, qb, m4, dag, np.empty((2, 4, n_s), np.float32))
            else:
                hk._u4_shared(got, n, qa, qb, m4s, dag, np.empty((2, 4, 4), np.float32))
            want = psi.copy()
            for i in range(2**n):
                if i & sa or i & sb:
                    continue
                rows = (i, i | sb, i | sa, i | sa | sb)
                for r, row in enumerate(rows):
                    terms = [cmul(*(mat[:, c, r] if dag else mat[:, r, c]), *psi[:, rows[c]],
                                  dag) for c in range(4)]
                    want[0, row] = ((terms[0][0] + terms[1][0]) + terms[2][0]) + terms[3][0]
                    want[1, row] = ((terms[0][1] + terms[1][1]) + terms[2][1]) + terms[3][1]
            np.testing.assert_array_equal(got, want, err_msg=f"u4 dag={dag}")


@pytest.mark.parametrize("which", ["paper", "power"])
def test_host_built_4x4_matrices_and_angle_gradients_match_dense_products(which):
    """The handlers' 4x4 builder (member gates applied one by one through their monomial
    generators) against the dense product of the gates' matrices in numpy, and its angle
    gradient against central differences of that product, in float64: the paper
    circuit's QCNN and pooling ops (rotations, Cirq power gates with their phase) and a
    per-sample fused layer with a CNOT (a constant member)."""
    from qrl.quantum.engines.host import host_kernels as hk
    from qrl.quantum.engines.host.host import _row_multipliers, make_host_plan, monomial

    circuit = build_circuit("paper", 5, 3, "Q") if which == "paper" else _power_circuit()
    hp = make_host_plan(circuit)
    ops = np.arange(hp.members4.shape[0])
    assert (hp.gate_b4 != 0).any() and ((hp.members4 == -2).any() or which == "paper")
    cols, vals = monomial(hp.gens4)
    rng = np.random.default_rng(11)
    n_s = 3
    theta = rng.uniform(-np.pi, np.pi, (len(_row_multipliers(hp, 0)), n_s))
    a_half, b_phase = _row_multipliers(hp, 0)[:, None], _row_multipliers(hp, 1)[:, None]

    def trig(th):
        return np.stack([np.cos(a_half * th), np.sin(a_half * th), np.cos(b_phase * th),
                         np.sin(b_phase * th)])

    def host(th):
        t4 = np.empty((len(ops), 2, 4, 4, n_s))
        hk.build_u4(hp.members4, cols, vals, hp.gate_b4, trig(th), t4, ops)
        return t4[:, 0] + 1j * t4[:, 1]  # [N4, 4, 4, N]

    def reference(th):  # per op: the product of its gates' dense matrices, member 0 first
        out = np.zeros((len(ops), 4, 4, n_s), complex)
        for t, row in enumerate(hp.members4):
            for k in range(n_s):
                u = np.eye(4, dtype=complex)
                for j, r in enumerate(row[row != -1]):
                    g = hp.gens4[t, j]
                    if r >= 0:
                        a, b, x = hp.gate_a4[t, j], hp.gate_b4[t, j], th[r, k]
                        g = np.exp(1j * b * x) * (np.cos(a * x / 2) * np.eye(4)
                                                  - 1j * np.sin(a * x / 2) * g)
                    u = g @ u
                out[t, ..., k] = u
        return out

    np.testing.assert_allclose(host(theta), reference(theta), atol=1e-12)
    cot = rng.normal(size=(len(ops), 2, 4, 4, n_s))
    dtheta = np.zeros_like(theta)
    hk.grad_u4(hp.members4, cols, vals, hp.gate_a4, hp.gate_b4, trig(theta), cot, dtheta,
               ops)

    def loss(th):  # the handlers' pairing: 2 Re sum(G * U), G = cot's re + i im
        u = reference(th)
        return 2 * np.sum(cot[:, 0] * u.real - cot[:, 1] * u.imag)

    rows = np.unique(hp.members4[hp.members4 >= 0])
    for r in rows[:: max(1, len(rows) // 12)]:
        for k in range(n_s):
            e = np.zeros_like(theta)
            e[r, k] = 1e-6
            fd = (loss(theta + e) - loss(theta - e)) / 2e-6
            assert abs(dtheta[r, k] - fd) < 1e-6 * max(1.0, abs(fd)), (r, k, dtheta[r, k], fd)
    with pytest.raises(ValueError, match="not monomial"):
        monomial(np.ones((1, 4, 4), complex))


def test_a_slow_first_compile_says_what_it_does_once(monkeypatch, capsys):
    """The handlers' first compile prints one start line and one 'done in' line on stderr;
    a second use (or a fast cache load) prints nothing."""
    import time

    from qrl.quantum.engines.host import host, host_ffi

    calls = []
    monkeypatch.setattr(host_ffi, "handler", lambda kind, real: calls.append(kind) or
                        time.sleep(0.2) or ("name", 0))
    monkeypatch.setattr(host, "_WARMED", set())
    monkeypatch.setattr(host, "SAY_AFTER_S", 0.05)
    host._compiled(np.float32)
    err = capsys.readouterr().err
    assert "compiling the host circuit engine (float32; numba" in err
    assert "done in" in err and err.count("\n") == 2
    host._compiled(np.float32)
    assert capsys.readouterr().err == "" and calls == ["forward", "backward"]
    monkeypatch.setattr(host, "SAY_AFTER_S", 5.0)   # a fast load says nothing
    host._compiled(np.float64)
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("lead,batch,threads,dtype", [
    ((), 33, 3, jnp.complex64), ((3,), 16, 2, jnp.complex64), ((), 33, 2, jnp.complex128),
    *(pytest.param(*c, marks=pytest.mark.slow) for c in [  # CI time
        ((), 33, 2, jnp.complex64), ((2,), 40, 4, jnp.complex64),
        ((3,), 16, 2, jnp.complex128)])])
def test_threads_give_one_threads_bits(lead, batch, threads, dtype):
    """A call split over threads (one problem: its samples in shares, 33 = 17 + 16 or
    11 x 3; vmapped problems: every other problem) gives one thread's readouts and
    gradients bit for bit (one thread's are checked against Cirq and jax.grad above)."""
    from qrl.quantum.engines.host import host_ffi
    from qrl.quantum.engines.host.host import host_readouts

    circuit = build_circuit("paper", 9, 4)
    assert 2**9 * batch * int(np.prod(lead)) >= host_ffi.THREAD_WORK  # it does split
    with jax.enable_x64(dtype == jnp.complex128):  # float64 arrays for its handler
        rng = np.random.default_rng(batch)
        real = jnp.zeros((), dtype).real.dtype
        inputs = jnp.asarray(rng.uniform(-np.pi, np.pi, (*lead, batch, circuit.n_inputs)), real)
        weights = jnp.asarray(rng.uniform(0, 2 * np.pi, (*lead, circuit.n_weights)), real)
        ct = jnp.asarray(rng.normal(size=(*lead, batch, circuit.n_readouts)), real)

        def run(n_threads):
            f = host_readouts(circuit, dtype, threads=n_threads)
            for _ in lead:
                f = jax.vmap(f)
            out, vjp = jax.vjp(f, inputs, weights)
            return [np.asarray(a) for a in (out, *vjp(ct))]

        for one, split in zip(run(1), run(threads), strict=True):
            np.testing.assert_array_equal(split, one)
        assert np.abs(run(1)[2]).max() > 1e-2  # the weights' gradients are not vacuous


def test_a_bad_thread_count_is_one_clear_error(monkeypatch):
    from qrl.quantum.engines.host.host import host_threads

    monkeypatch.setenv("QRL_HOST_THREADS", "two")
    with pytest.raises(ConfigError, match="QRL_HOST_THREADS='two': use a whole number"):
        host_threads()
    monkeypatch.setenv("QRL_HOST_THREADS", "3")
    assert host_threads() == 3
