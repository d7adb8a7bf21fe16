"""Compiled CPU loops (numba) for small statevectors: a whole batch through a list of ops.

The states of a batch of N samples are one real array psi [2, 2^n, N] (re, im), the
samples on the fast axis, so that every innermost loop runs over samples and compiles to
vector instructions. An op with a matrix per sample is one loop nest over the whole state
(a call per run of rows cost more than the arithmetic at these sizes); it reads psi and
writes a small scratch, copied back (LLVM vectorises a loop whose stores go to another
array than its loads after one overlap check, and leaves a loop that reads and writes rows
of one array scalar); a shared op updates its runs in place through one view per row and
part (re, im), which LLVM takes for separate arrays and vectorises. An op is a row of
`program` [n_ops, 4] = (kind, qubit a, qubit b, table index):

    U2    2x2 on qubit a:                     table [N2, 2, 2, 2, N] (op, re/im, row, col)
    U4    4x4 on qubits (a, b), a the high bit: table [N4, 2, 4, 4, N]
    PERM  amplitudes permuted, new = old[perm]: perms [P, 2^n] and their inverses

Qubit 0 is the most significant bit of an amplitude's index (as everywhere in qrl). The
samples of a call are one problem's (the handlers run vmapped problems one after another):
an op whose matrix reads only weights (flagged shared) has one matrix for all of them,
whose 8 or 32 entries are scalars, and then each run of contiguous rows x samples is one
long loop (`_u2_shared`, `_u4_shared`: 2-4x faster than a loop per row at 10 qubits);
an op that reads inputs has a matrix per sample and a loop per row over the samples.

The kernels whose arrays never share memory (the cotangents, the per-sample ops) are
compiled with numba's `noalias` flag (`_jit_noalias`): LLVM then vectorises them without
runtime overlap checks, which at 32 samples per row cost more than the loop.

The kernels are compiled without numba's reference counting (`_nrt=False`): every row or
run they touch is a view (`psi[0, j]`, `f[0, o:o + run]`), and numba counts each view's
references with two atomic operations, which at 4-5 qubits took more than half of a
CartPole training process's time (perf: NRT_incref / NRT_decref). They allocate nothing:
the public entry points that need scratch (`forward`, `backward`, `build_u4`, `grad_u2`,
`grad_u4`) allocate it once per call and hand it to their counting-free cores, and the
callers own every array a kernel sees.

No fast-math flags, not even FMA contraction: with them numba's in-process compile and
its cached code rounded differently (measured: the same inputs gave states 1e-7 apart), so
a run's numbers depended on whether the cache was warm. Plain IEEE arithmetic gives the
same bits either way (`tests/test_host_engine.py`).

`build_u2` / `build_u4` make the ops' matrices from their gates' cos/sin and `grad_u2` /
`grad_u4` turn the matrices' cotangents into d/d(angle). `forward` gives the readouts and
the final states; `backward` runs the adjoint sweep
(Jones & Gacon 2020: undo psi, take the op's cotangent, undo lambda, op by op in reverse)
and gives each matrix's cotangent G[r, c] = sum over the op's other qubits of
conj(lambda)[r] psi[c], per sample.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba.core.compiler import Compiler

U2, U4, PERM = 0, 1, 2

# the entry points that allocate (scratch, once per call) and the kernels, which do not:
# without reference counting a view costs nothing (see the module docstring)
_alloc = nb.njit(cache=True, nogil=True)
_jit = nb.njit(cache=True, nogil=True, _nrt=False)


class _NoAliasCompiler(Compiler):
    """numba's compiler with its `noalias` flag on (not a public jit option): every
    pointer argument (an array's data) is marked noalias for LLVM."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.state.flags.noalias = True


# for kernels whose array arguments never share memory (a promise the callers keep): LLVM
# then vectorises their loops without runtime overlap checks, which at 32 samples per row
# cost more than the loop (a 2x2 op's cotangent at 10 qubits x 32: 57 -> 32 us, bit for bit)
_jit_noalias = nb.njit(cache=True, nogil=True, _nrt=False, pipeline_class=_NoAliasCompiler)
# inlined into the caller at numba IR level: a call passing arrays cost their reference
# counting (~100 ns here, before the kernels dropped it), more than a 4x4 gate's arithmetic
_inline = nb.njit(cache=True, nogil=True, inline="always")


@_jit_noalias
def _u2(psi, n, q, m, dag, t):
    """psi [2, 2^n, N] <- M (or M^dagger) on qubit q, in place; m [2, 2, 2, N] (re/im, row,
    col), t [2, 2, N] scratch. The amplitudes with qubit q at 0 come in runs of
    s = 2^(n-1-q) rows, each followed by its partner run (q at 1); each pair of rows is
    written to t and copied back (a loop that reads and writes the same rows of psi would
    stay scalar)."""
    s = 1 << (n - 1 - q)
    n_s = psi.shape[2]
    for h in range(0, psi.shape[1], 2 * s):
        for j in range(h, h + s):
            if dag:
                for k in range(n_s):
                    xr, xi, yr, yi = psi[0, j, k], psi[1, j, k], psi[0, j + s, k], psi[1, j + s, k]
                    ar, ai, br, bi = m[0, 0, 0, k], m[1, 0, 0, k], m[0, 1, 0, k], m[1, 1, 0, k]
                    cr, ci, dr, di = m[0, 0, 1, k], m[1, 0, 1, k], m[0, 1, 1, k], m[1, 1, 1, k]
                    t[0, 0, k] = ar * xr + ai * xi + br * yr + bi * yi
                    t[1, 0, k] = ar * xi - ai * xr + br * yi - bi * yr
                    t[0, 1, k] = cr * xr + ci * xi + dr * yr + di * yi
                    t[1, 1, k] = cr * xi - ci * xr + dr * yi - di * yr
            else:
                for k in range(n_s):
                    xr, xi, yr, yi = psi[0, j, k], psi[1, j, k], psi[0, j + s, k], psi[1, j + s, k]
                    ar, ai, br, bi = m[0, 0, 0, k], m[1, 0, 0, k], m[0, 0, 1, k], m[1, 0, 1, k]
                    cr, ci, dr, di = m[0, 1, 0, k], m[1, 1, 0, k], m[0, 1, 1, k], m[1, 1, 1, k]
                    t[0, 0, k] = ar * xr - ai * xi + br * yr - bi * yi
                    t[1, 0, k] = ar * xi + ai * xr + br * yi + bi * yr
                    t[0, 1, k] = cr * xr - ci * xi + dr * yr - di * yi
                    t[1, 1, k] = cr * xi + ci * xr + dr * yi + di * yr
            for k in range(n_s):
                psi[0, j, k] = t[0, 0, k]
                psi[1, j, k] = t[1, 0, k]
                psi[0, j + s, k] = t[0, 1, k]
                psi[1, j + s, k] = t[1, 1, k]


@_jit_noalias
def _u4(psi, n, qa, qb, m, dag, t):
    """psi [2, 2^n, N] <- M (or M^dagger) on qubits (qa, qb), qa the high bit, in place;
    m [2, 4, 4, N], t [2, 4, N] scratch. Each output row is summed in the order of a running
    sum over the columns."""
    sa, sb = 1 << (n - 1 - qa), 1 << (n - 1 - qb)
    n_s = psi.shape[2]
    for i in range(psi.shape[1]):
        if i & sa or i & sb:
            continue
        i0, i1, i2, i3 = i, i | sb, i | sa, i | sa | sb
        for r in range(4):
            for k in range(n_s):
                x0r, x0i, x1r, x1i = psi[0, i0, k], psi[1, i0, k], psi[0, i1, k], psi[1, i1, k]
                x2r, x2i, x3r, x3i = psi[0, i2, k], psi[1, i2, k], psi[0, i3, k], psi[1, i3, k]
                if dag:  # entries m[c, r], conjugated
                    e0r, e0i, e1r, e1i = m[0, 0, r, k], -m[1, 0, r, k], m[0, 1, r, k], \
                        -m[1, 1, r, k]
                    e2r, e2i, e3r, e3i = m[0, 2, r, k], -m[1, 2, r, k], m[0, 3, r, k], \
                        -m[1, 3, r, k]
                else:
                    e0r, e0i, e1r, e1i = m[0, r, 0, k], m[1, r, 0, k], m[0, r, 1, k], m[1, r, 1, k]
                    e2r, e2i, e3r, e3i = m[0, r, 2, k], m[1, r, 2, k], m[0, r, 3, k], m[1, r, 3, k]
                t[0, r, k] = (((e0r * x0r - e0i * x0i) + (e1r * x1r - e1i * x1i))
                              + (e2r * x2r - e2i * x2i)) + (e3r * x3r - e3i * x3i)
                t[1, r, k] = (((e0r * x0i + e0i * x0r) + (e1r * x1i + e1i * x1r))
                              + (e2r * x2i + e2i * x2r)) + (e3r * x3i + e3i * x3r)
        for k in range(n_s):
            psi[0, i0, k] = t[0, 0, k]
            psi[1, i0, k] = t[1, 0, k]
            psi[0, i1, k] = t[0, 1, k]
            psi[1, i1, k] = t[1, 1, k]
            psi[0, i2, k] = t[0, 2, k]
            psi[1, i2, k] = t[1, 2, k]
            psi[0, i3, k] = t[0, 3, k]
            psi[1, i3, k] = t[1, 3, k]


@_inline
def _pair_run(x0r, x0i, x1r, x1i, ar, ai, br, bi, cr, ci, dr, di):
    """x0, x1 <- a x0 + b x1, c x0 + d x1 over one contiguous run (re/im views), in place:
    the views are separate arrays to LLVM, which then vectorises the in-place loop."""
    for e in range(x0r.shape[0]):
        xr, xi, yr, yi = x0r[e], x0i[e], x1r[e], x1i[e]
        x0r[e] = ar * xr - ai * xi + br * yr - bi * yi
        x0i[e] = ar * xi + ai * xr + br * yi + bi * yr
        x1r[e] = cr * xr - ci * xi + dr * yr - di * yi
        x1i[e] = cr * xi + ci * xr + dr * yi + di * yr


@_jit
def _u2_shared(psi, n, q, m, dag):
    """As _u2 for a matrix shared by every sample of psi: m [2, 2, 2] (re/im, row, col).
    Its entries are scalars, so each run of s = 2^(n-1-q) rows x N samples and its partner
    run are one long contiguous loop (per-sample matrices need a loop per row). The
    adjoint's entries are conj(m[c, r]): the same arithmetic as _u2's adjoint, bit for bit
    (x - (-y) rounds as x + y)."""
    s = 1 << (n - 1 - q)
    d, n_s = psi.shape[1], psi.shape[2]
    f = psi.reshape(2, d * n_s)
    if dag:
        ar, ai, br, bi = m[0, 0, 0], -m[1, 0, 0], m[0, 1, 0], -m[1, 1, 0]
        cr, ci, dr, di = m[0, 0, 1], -m[1, 0, 1], m[0, 1, 1], -m[1, 1, 1]
    else:
        ar, ai, br, bi = m[0, 0, 0], m[1, 0, 0], m[0, 0, 1], m[1, 0, 1]
        cr, ci, dr, di = m[0, 1, 0], m[1, 1, 0], m[0, 1, 1], m[1, 1, 1]
    run = s * n_s
    for h in range(0, d, 2 * s):
        o, p = h * n_s, (h + s) * n_s
        _pair_run(f[0, o:o + run], f[1, o:o + run], f[0, p:p + run], f[1, p:p + run],
                  ar, ai, br, bi, cr, ci, dr, di)


@_inline
def _quad_run(a0, b0, a1, b1, a2, b2, a3, b3, e):
    """Rows 0-3 (re a, im b; contiguous views) <- E rows, E = e [2, 4, 4] as scalars; each
    output summed in _u4's order."""
    e00r, e00i, e01r, e01i = e[0, 0, 0], e[1, 0, 0], e[0, 0, 1], e[1, 0, 1]
    e02r, e02i, e03r, e03i = e[0, 0, 2], e[1, 0, 2], e[0, 0, 3], e[1, 0, 3]
    e10r, e10i, e11r, e11i = e[0, 1, 0], e[1, 1, 0], e[0, 1, 1], e[1, 1, 1]
    e12r, e12i, e13r, e13i = e[0, 1, 2], e[1, 1, 2], e[0, 1, 3], e[1, 1, 3]
    e20r, e20i, e21r, e21i = e[0, 2, 0], e[1, 2, 0], e[0, 2, 1], e[1, 2, 1]
    e22r, e22i, e23r, e23i = e[0, 2, 2], e[1, 2, 2], e[0, 2, 3], e[1, 2, 3]
    e30r, e30i, e31r, e31i = e[0, 3, 0], e[1, 3, 0], e[0, 3, 1], e[1, 3, 1]
    e32r, e32i, e33r, e33i = e[0, 3, 2], e[1, 3, 2], e[0, 3, 3], e[1, 3, 3]
    for k in range(a0.shape[0]):
        x0r, x0i, x1r, x1i = a0[k], b0[k], a1[k], b1[k]
        x2r, x2i, x3r, x3i = a2[k], b2[k], a3[k], b3[k]
        a0[k] = (((e00r * x0r - e00i * x0i) + (e01r * x1r - e01i * x1i))
                 + (e02r * x2r - e02i * x2i)) + (e03r * x3r - e03i * x3i)
        b0[k] = (((e00r * x0i + e00i * x0r) + (e01r * x1i + e01i * x1r))
                 + (e02r * x2i + e02i * x2r)) + (e03r * x3i + e03i * x3r)
        a1[k] = (((e10r * x0r - e10i * x0i) + (e11r * x1r - e11i * x1i))
                 + (e12r * x2r - e12i * x2i)) + (e13r * x3r - e13i * x3i)
        b1[k] = (((e10r * x0i + e10i * x0r) + (e11r * x1i + e11i * x1r))
                 + (e12r * x2i + e12i * x2r)) + (e13r * x3i + e13i * x3r)
        a2[k] = (((e20r * x0r - e20i * x0i) + (e21r * x1r - e21i * x1i))
                 + (e22r * x2r - e22i * x2i)) + (e23r * x3r - e23i * x3i)
        b2[k] = (((e20r * x0i + e20i * x0r) + (e21r * x1i + e21i * x1r))
                 + (e22r * x2i + e22i * x2r)) + (e23r * x3i + e23i * x3r)
        a3[k] = (((e30r * x0r - e30i * x0i) + (e31r * x1r - e31i * x1i))
                 + (e32r * x2r - e32i * x2i)) + (e33r * x3r - e33i * x3i)
        b3[k] = (((e30r * x0i + e30i * x0r) + (e31r * x1i + e31i * x1r))
                 + (e32r * x2i + e32i * x2r)) + (e33r * x3i + e33i * x3r)


@_jit
def _u4_shared(psi, n, qa, qb, m, dag, e):
    """As _u4 for a matrix shared by every sample of psi: m [2, 4, 4] (the entries used:
    m, or conj(m^T) for the adjoint, as _u4 forms them, into the scratch e [2, 4, 4]). The
    four rows of a group come in contiguous runs of min(2^(n-1-qa), 2^(n-1-qb)) rows x N
    samples, one loop each."""
    sa, sb = 1 << (n - 1 - qa), 1 << (n - 1 - qb)
    d, n_s = psi.shape[1], psi.shape[2]
    for r in range(4):
        for c in range(4):
            if dag:
                e[0, r, c], e[1, r, c] = m[0, c, r], -m[1, c, r]
            else:
                e[0, r, c], e[1, r, c] = m[0, r, c], m[1, r, c]
    step = min(sa, sb)
    run = step * n_s
    f = psi.reshape(2, d * n_s)
    for i in range(0, d, step):
        if i & sa or i & sb:
            continue
        o0, o1, o2, o3 = i * n_s, (i | sb) * n_s, (i | sa) * n_s, (i | sa | sb) * n_s
        _quad_run(f[0, o0:o0 + run], f[1, o0:o0 + run], f[0, o1:o1 + run],
                  f[1, o1:o1 + run], f[0, o2:o2 + run], f[1, o2:o2 + run],
                  f[0, o3:o3 + run], f[1, o3:o3 + run], e)


@_jit
def _copy_flat(dst, src):
    """dst <- src, two C-contiguous arrays of one size, element by element (an array
    assignment would take numba's overlap-checked copy, which needs reference counting)."""
    a, b = dst.reshape(dst.size), src.reshape(src.size)
    for k in range(a.shape[0]):
        a[k] = b[k]


@_jit
def _permute(x, p, tmp, done):
    """x <- x[p] in place, cycle by cycle: each moved row is copied once (fixed rows, half
    of a CNOT's, not at all); tmp [N] and done [2^n] (bool) scratch."""
    d = x.shape[0]
    done[:] = False
    for i in range(d):
        if done[i] or p[i] == i:
            continue
        _copy_flat(tmp, x[i])
        j = i
        while True:
            done[j] = True
            k = p[j]
            if k == i:
                _copy_flat(x[j], tmp)
                break
            _copy_flat(x[j], x[k])
            j = k


@_jit
def _apply(psi, n, op, tables, perms, inverses, dag, scratch):
    """One op of the program on the state psi [2, 2^n, N] (its adjoint if `dag`);
    tables = (t2, t4, s2, s4, sh2, sh4) (see forward), scratch = (t [2, 4, N], e [2, 4, 4],
    done [2^n] bool)."""
    t_s, e, done = scratch
    t2, t4, s2, s4, sh2, sh4 = tables
    kind, qa, qb, t = op[0], op[1], op[2], op[3]
    if kind == U2:
        if sh2[t]:
            _u2_shared(psi, n, qa, s2[t], dag)
        else:
            _u2(psi, n, qa, t2[t], dag, t_s)
    elif kind == U4:
        if sh4[t]:
            _u4_shared(psi, n, qa, qb, s4[t], dag, e)
        else:
            _u4(psi, n, qa, qb, t4[t], dag, t_s)
    else:
        p = inverses[t] if dag else perms[t]
        _permute(psi[0], p, t_s[0, 0], done)
        _permute(psi[1], p, t_s[0, 0], done)


@_jit_noalias
def _u2_cotangent(lam, psi, n, q, g):
    """g[r, c] += sum over the other qubits of conj(lambda)[r] psi[c] per sample, for a
    2x2 op on qubit q; lam, psi [2, 2^n, N], g [2, 2, 2, N]."""
    s = 1 << (n - 1 - q)
    for h in range(0, psi.shape[1], 2 * s):
        for j in range(h, h + s):
            for r in range(2):
                a = j + r * s
                for k in range(psi.shape[2]):
                    lr, li = lam[0, a, k], lam[1, a, k]
                    p0r, p0i, p1r, p1i = psi[0, j, k], psi[1, j, k], psi[0, j + s, k], \
                        psi[1, j + s, k]
                    g[0, r, 0, k] += lr * p0r + li * p0i
                    g[1, r, 0, k] += lr * p0i - li * p0r
                    g[0, r, 1, k] += lr * p1r + li * p1i
                    g[1, r, 1, k] += lr * p1i - li * p1r


@_jit_noalias
def _u4_cotangent(lam, psi, n, qa, qb, g):
    """As _u2_cotangent for a 4x4 op on qubits (qa, qb); g [2, 4, 4, N]. Per pair of
    columns, one pass over the groups of four rows; per group, a loop per row r of g
    through per-row views (four stores per loop: LLVM vectorises it; with all sixteen
    entries in one loop it needed too many overlap checks and stayed scalar, 225-305
    against 72-100 us at 10 qubits x 32). Each entry is still summed over the groups in
    order."""
    sa, sb = 1 << (n - 1 - qa), 1 << (n - 1 - qb)
    n_s = psi.shape[2]
    for cp in range(2):
        cb = sa if cp else 0
        for i in range(psi.shape[1]):
            if i & sa or i & sb:
                continue
            b0 = i | cb
            b1 = b0 | sb
            x0, x1, y0, y1 = psi[0, b0], psi[1, b0], psi[0, b1], psi[1, b1]
            for r in range(4):
                a = i | (sb if r & 1 else 0) | (sa if r & 2 else 0)
                g0r, g0i = g[0, r, 2 * cp], g[1, r, 2 * cp]
                g1r, g1i = g[0, r, 2 * cp + 1], g[1, r, 2 * cp + 1]
                l0, l1 = lam[0, a], lam[1, a]
                for k in range(n_s):
                    lr, li = l0[k], l1[k]
                    p0r, p0i, p1r, p1i = x0[k], x1[k], y0[k], y1[k]
                    g0r[k] += lr * p0r + li * p0i
                    g0i[k] += lr * p0i - li * p0r
                    g1r[k] += lr * p1r + li * p1i
                    g1i[k] += lr * p1i - li * p1r


@_jit
def _cotangent(lam, psi, n, op, g2, g4):
    """Add conj(lambda)[r] psi[c], over the op's other qubits, into its cotangent."""
    kind, qa, qb, t = op[0], op[1], op[2], op[3]
    if kind == U2:
        _u2_cotangent(lam, psi, n, qa, g2[t])
    elif kind == U4:
        _u4_cotangent(lam, psi, n, qa, qb, g4[t])


@_jit
def _probs_readouts(re, im, signs, out, p):
    """out[r, k] = sum_i signs[i, r] |psi_i[k]|^2; re, im [2^n, N], out [R, N]; p [N]
    scratch."""
    out[:] = 0.0
    for i in range(re.shape[0]):
        _square_rows(p, re[i], im[i])
        for r in range(signs.shape[1]):
            _axpy_rows(out[r], signs[i, r], p)


@_jit
def _square_rows(p, xr, xi):
    for k in range(p.shape[0]):
        p[k] = xr[k] * xr[k] + xi[k] * xi[k]


@_jit
def _axpy_rows(y, a, x):
    for k in range(y.shape[0]):
        y[k] += a * x[k]


@_alloc
def _scratch(psi):
    """The kernels' scratch for states like psi [2, 2^n, N]: (t [2, 4, N], e [2, 4, 4],
    done [2^n]) for _apply and a row [N]."""
    n_s = psi.shape[2]
    return ((np.empty((2, 4, n_s), psi.dtype), np.empty((2, 4, 4), psi.dtype),
             np.empty(psi.shape[1], np.bool_)), np.empty(n_s, psi.dtype))


@_alloc
def forward(program, n, perms, inverses, tables, signs, psi, readouts):
    """Run every sample from |0...0>: final states into psi [2, 2^n, N] and readouts
    [R, N] = sum_i signs[i, r] |psi_i|^2. tables = (t2, t4, s2, s4, sh2, sh4): the ops'
    matrices per sample (t2 [N2, 2, 2, 2, N], t4 [N4, 2, 4, 4, N]) and, for the ops
    flagged in sh2 [N2] / sh4 [N4], the one matrix of all N samples (s2 [N2, 2, 2, 2], s4
    [N4, 2, 4, 4]; the batch is then one problem's samples)."""
    scratch, row = _scratch(psi)
    _forward(program, n, perms, inverses, tables, signs, psi, readouts, scratch, row)


@_jit
def _forward(program, n, perms, inverses, tables, signs, psi, readouts, scratch, row):
    """forward's body, its scratch given (_scratch)."""
    psi[:] = 0.0
    psi[0, 0, :] = 1.0
    for o in range(program.shape[0]):
        _apply(psi, n, program[o], tables, perms, inverses, False, scratch)
    _probs_readouts(psi[0], psi[1], signs, readouts, row)


@_alloc
def backward(program, n, perms, inverses, tables, signs, psi_out, ct, g2, g4):
    """The adjoint sweep from the final states psi_out [2, 2^n, N] and the readouts'
    cotangent ct [R, N]; the matrices' cotangents are added into g2, g4 (zeros on entry;
    per sample, shared ops too); tables as in forward."""
    scratch, w = _scratch(psi_out)
    _backward(program, n, perms, inverses, tables, signs, psi_out.copy(),
              np.empty_like(psi_out), ct, g2, g4, scratch, w)


@_jit
def _backward(program, n, perms, inverses, tables, signs, psi, lam, ct, g2, g4, scratch,
              w):
    """backward's body on psi (the final states, undone in place), lam [2, 2^n, N] and
    w [N] scratch, and _apply's scratch."""
    d = psi.shape[1]
    for i in range(d):
        w[:] = 0.0
        for r in range(signs.shape[1]):
            _axpy_rows(w, signs[i, r], ct[r])
        _times_rows(lam[0, i], w, psi[0, i])
        _times_rows(lam[1, i], w, psi[1, i])
    for o in range(program.shape[0] - 1, -1, -1):
        op = program[o]
        _apply(psi, n, op, tables, perms, inverses, True, scratch)
        _cotangent(lam, psi, n, op, g2, g4)
        _apply(lam, n, op, tables, perms, inverses, True, scratch)


@_jit
def _times_rows(out, a, x):
    for k in range(out.shape[0]):
        out[k] = a[k] * x[k]


@_jit
def _gate_left(ar, ai, br, bi, cr, ci, dr, di, p, b, c, s, pc, ps, transpose):
    """u <- G u per sample, u = [[a, b], [c, d]] as re/im rows [N], for the gate
    G = e^{i b th} [c I - i s P] (P = X, Y, Z for p = 0, 1, 2; c, s = cos, sin(a th / 2)
    and pc, ps = cos, sin(b th) as [N] rows); G^T if `transpose` (only Y is not
    symmetric: s -> -s)."""
    ys = -1.0 if transpose else 1.0
    for k in range(ar.shape[0]):
        ck, sk = c[k], s[k]
        if p == 1:
            sk = ys * sk
        if p == 0:
            m00r, m00i, m01r, m01i, m10r, m10i, m11r, m11i = ck, 0.0, 0.0, -sk, 0.0, -sk, ck, 0.0
        elif p == 1:
            m00r, m00i, m01r, m01i, m10r, m10i, m11r, m11i = ck, 0.0, -sk, 0.0, sk, 0.0, ck, 0.0
        else:
            m00r, m00i, m01r, m01i, m10r, m10i, m11r, m11i = ck, -sk, 0.0, 0.0, 0.0, 0.0, ck, sk
        if b != 0.0:
            q_r, q_i = pc[k], ps[k]
            m00r, m00i = q_r * m00r - q_i * m00i, q_r * m00i + q_i * m00r
            m01r, m01i = q_r * m01r - q_i * m01i, q_r * m01i + q_i * m01r
            m10r, m10i = q_r * m10r - q_i * m10i, q_r * m10i + q_i * m10r
            m11r, m11i = q_r * m11r - q_i * m11i, q_r * m11i + q_i * m11r
        xr, xi, yr, yi = ar[k], ai[k], cr[k], ci[k]
        ar[k] = m00r * xr - m00i * xi + m01r * yr - m01i * yi
        ai[k] = m00r * xi + m00i * xr + m01r * yi + m01i * yr
        cr[k] = m10r * xr - m10i * xi + m11r * yr - m11i * yi
        ci[k] = m10r * xi + m10i * xr + m11r * yi + m11i * yr
        xr, xi, yr, yi = br[k], bi[k], dr[k], di[k]
        br[k] = m00r * xr - m00i * xi + m01r * yr - m01i * yi
        bi[k] = m00r * xi + m00i * xr + m01r * yi + m01i * yr
        dr[k] = m10r * xr - m10i * xi + m11r * yr - m11i * yi
        di[k] = m10r * xi + m10i * xr + m11r * yi + m11i * yr


@_jit
def build_u2(members, gb, gp, trig, t2, ops):
    """The matrix per sample of each 2x2 op t in `ops`, the product of its member gates
    (member 0 first): members [N2, K] (rows of the angle table, -1 pads), gb [N2, K] the
    gates' phase multipliers, gp [N2, K] their Pauli (0, 1, 2); trig [4, A, N] = cos, sin
    of (a th / 2) and cos, sin of (b th) per angle row; into t2 [N2, 2, 2, 2, N] (op, re/im,
    row, col, sample)."""
    for t in ops:
        ur, ui = t2[t, 0], t2[t, 1]
        ur[:] = 0.0
        ui[:] = 0.0
        ur[0, 0] = 1.0
        ur[1, 1] = 1.0
        for j in range(members.shape[1]):
            row = members[t, j]
            if row < 0:
                break
            _gate_left(ur[0, 0], ui[0, 0], ur[0, 1], ui[0, 1], ur[1, 0], ui[1, 0], ur[1, 1],
                       ui[1, 1], gp[t, j], gb[t, j], trig[0, row], trig[1, row],
                       trig[2, row], trig[3, row], False)


@_jit
def _gate_grad(dth, w0r, w0i, w1r, w1i, w2r, w2i, w3r, w3i,
               p0r, p0i, p1r, p1i, p2r, p2i, p3r, p3i, p, a, b, c, s, pc, ps):
    """dth += 2 Re sum_ab (W P^T)_ab G'_ab per sample: W, P 2x2 as re/im rows (entries
    00, 01, 10, 11), G' the derivative in th of G = e^{i b th} [c I - i s P_p], i.e.
    e^{i b th} (i b m + dm) with m = c I - i s P and dm its derivative."""
    for k in range(dth.shape[0]):
        ck, sk = c[k], s[k]
        dc, ds = -0.5 * a * sk, 0.5 * a * ck
        if p == 0:
            m0r, m0i, m1r, m1i, m2r, m2i, m3r, m3i = ck, 0.0, 0.0, -sk, 0.0, -sk, ck, 0.0
            d0r, d0i, d1r, d1i, d2r, d2i, d3r, d3i = dc, 0.0, 0.0, -ds, 0.0, -ds, dc, 0.0
        elif p == 1:
            m0r, m0i, m1r, m1i, m2r, m2i, m3r, m3i = ck, 0.0, -sk, 0.0, sk, 0.0, ck, 0.0
            d0r, d0i, d1r, d1i, d2r, d2i, d3r, d3i = dc, 0.0, -ds, 0.0, ds, 0.0, dc, 0.0
        else:
            m0r, m0i, m1r, m1i, m2r, m2i, m3r, m3i = ck, -sk, 0.0, 0.0, 0.0, 0.0, ck, sk
            d0r, d0i, d1r, d1i, d2r, d2i, d3r, d3i = dc, -ds, 0.0, 0.0, 0.0, 0.0, dc, ds
        q_r, q_i = pc[k], ps[k]
        acc = 0.0  # the four entries ab written out (numba cannot index mixed tuples)
        zr = (w0r[k] * p0r[k] - w0i[k] * p0i[k] + w1r[k] * p1r[k] - w1i[k] * p1i[k])
        zi = (w0r[k] * p0i[k] + w0i[k] * p0r[k] + w1r[k] * p1i[k] + w1i[k] * p1r[k])
        er, ei = d0r - b * m0i, d0i + b * m0r
        acc += zr * (q_r * er - q_i * ei) - zi * (q_r * ei + q_i * er)
        zr = (w0r[k] * p2r[k] - w0i[k] * p2i[k] + w1r[k] * p3r[k] - w1i[k] * p3i[k])
        zi = (w0r[k] * p2i[k] + w0i[k] * p2r[k] + w1r[k] * p3i[k] + w1i[k] * p3r[k])
        er, ei = d1r - b * m1i, d1i + b * m1r
        acc += zr * (q_r * er - q_i * ei) - zi * (q_r * ei + q_i * er)
        zr = (w2r[k] * p0r[k] - w2i[k] * p0i[k] + w3r[k] * p1r[k] - w3i[k] * p1i[k])
        zi = (w2r[k] * p0i[k] + w2i[k] * p0r[k] + w3r[k] * p1i[k] + w3i[k] * p1r[k])
        er, ei = d2r - b * m2i, d2i + b * m2r
        acc += zr * (q_r * er - q_i * ei) - zi * (q_r * ei + q_i * er)
        zr = (w2r[k] * p2r[k] - w2i[k] * p2i[k] + w3r[k] * p3r[k] - w3i[k] * p3i[k])
        zi = (w2r[k] * p2i[k] + w2i[k] * p2r[k] + w3r[k] * p3i[k] + w3i[k] * p3r[k])
        er, ei = d3r - b * m3i, d3i + b * m3r
        acc += zr * (q_r * er - q_i * ei) - zi * (q_r * ei + q_i * er)
        dth[k] += 2.0 * acc


@_alloc
def grad_u2(members, ga, gb, gp, trig, g2, dtheta, ops):
    """d(loss)/d(theta) [A, N] added from the cotangents G [N2, 2, 2, 2, N] of the 2x2 ops in
    `ops` (the sweep's sum of conj(lambda) psi^T; trig as in build_u2). For member j of
    U = G_K ... G_1 with S the gates after it and P those before: 2 Re sum (S^T G P^T) * G_j'
    (JAX's unconjugated cotangent pairing); W = S^T G runs from G down the members."""
    kmax, n_s = members.shape[1], trig.shape[2]
    _grad_u2(members, ga, gb, gp, trig, g2, dtheta, ops,
             np.empty((kmax, 2, 2, 2, n_s), g2.dtype), np.empty((2, 2, 2, n_s), g2.dtype))


@_jit
def _grad_u2(members, ga, gb, gp, trig, g2, dtheta, ops, pre, w):
    """grad_u2's body; scratch pre [K, 2, 2, 2, N] (P_j per member) and w [2, 2, 2, N]."""
    kmax = members.shape[1]
    for t in ops:
        m = 0
        for j in range(kmax):
            row = members[t, j]
            if row < 0:
                break
            if j == 0:
                pre[0] = 0.0
                pre[0, 0, 0, 0] = 1.0
                pre[0, 0, 1, 1] = 1.0
            else:
                _copy_flat(pre[j], pre[j - 1])
                r = members[t, j - 1]
                q = pre[j]
                _gate_left(q[0, 0, 0], q[1, 0, 0], q[0, 0, 1], q[1, 0, 1], q[0, 1, 0],
                           q[1, 1, 0], q[0, 1, 1], q[1, 1, 1], gp[t, j - 1], gb[t, j - 1],
                           trig[0, r], trig[1, r], trig[2, r], trig[3, r], False)
            m += 1
        _copy_flat(w, g2[t])
        for j in range(m - 1, -1, -1):
            r = members[t, j]
            q = pre[j]
            _gate_grad(dtheta[r], w[0, 0, 0], w[1, 0, 0], w[0, 0, 1], w[1, 0, 1], w[0, 1, 0],
                       w[1, 1, 0], w[0, 1, 1], w[1, 1, 1],
                       q[0, 0, 0], q[1, 0, 0], q[0, 0, 1], q[1, 0, 1], q[0, 1, 0],
                       q[1, 1, 0], q[0, 1, 1], q[1, 1, 1], gp[t, j], ga[t, j], gb[t, j],
                       trig[0, r], trig[1, r], trig[2, r], trig[3, r])
            _gate_left(w[0, 0, 0], w[1, 0, 0], w[0, 0, 1], w[1, 0, 1], w[0, 1, 0],
                       w[1, 1, 0], w[0, 1, 1], w[1, 1, 1], gp[t, j], gb[t, j],
                       trig[0, r], trig[1, r], trig[2, r], trig[3, r], True)



@_inline
def _gate4_left(u, x, cols, vals, t, j, row, b, trig, k, transpose):
    """x <- G u (G^T u if `transpose`), u and x one sample's 4x4 [2, 4, 4] (re/im),
    for member j of 4x4 op t: G = e^{i b th} [c I - i s P] (c, s, pc, ps = trig[:, row,
    k]) or, for a constant gate (row -2), G = P. P is monomial, one entry per row:
    P[r, cols[t, j, r]] = vals[t, j, :, r] (re, im), as Pauli strings, CNOT and CZ are.
    Two loops, not one with a branch: the rotation's scalars then keep the arrays' dtype
    (a float64 default for the constant case made numba compute the float32 path in
    float64)."""
    if row < 0:
        for m in range(4):
            src = m if transpose else cols[t, j, m]
            dst = cols[t, j, m] if transpose else m
            vr, vi = vals[t, j, 0, m], vals[t, j, 1, m]
            for c in range(4):
                xr, xi = u[0, src, c], u[1, src, c]
                x[0, dst, c] = vr * xr - vi * xi
                x[1, dst, c] = vr * xi + vi * xr
        return
    ck, sk, q_r, q_i = trig[0, row, k], trig[1, row, k], trig[2, row, k], trig[3, row, k]
    for m in range(4):
        src = m if transpose else cols[t, j, m]
        dst = cols[t, j, m] if transpose else m
        vr, vi = vals[t, j, 0, m], vals[t, j, 1, m]
        for c in range(4):
            xr, xi = u[0, src, c], u[1, src, c]
            yr, yi = vr * xr - vi * xi, vr * xi + vi * xr
            yr, yi = ck * u[0, dst, c] + sk * yi, ck * u[1, dst, c] - sk * yr
            if b != 0.0:
                yr, yi = q_r * yr - q_i * yi, q_r * yi + q_i * yr
            x[0, dst, c] = yr
            x[1, dst, c] = yi


@_alloc
def build_u4(members, cols, vals, gb, trig, t4, ops):
    """The matrix per sample of each 4x4 op t in `ops`, the product of its member gates
    (member 0 first): members [N4, K] (rows of the angle table, -2 a constant gate, -1
    pads), cols [N4, K, 4] and vals [N4, K, 2, 4] each gate's Pauli string (or constant
    matrix) in the op's frame (see _gate4_left), gb [N4, K] their phase multipliers; trig
    as in build_u2; into t4 [N4, 2, 4, 4, N] (op, re/im, row, col, sample). One sample at
    a time: the 4x4 ops are shared by a problem's samples in every built-in architecture
    (built once per problem), where a loop over samples would run 1-3 long."""
    _build_u4(members, cols, vals, gb, trig, t4, ops, np.empty((2, 4, 4), t4.dtype),
              np.empty((2, 4, 4), t4.dtype))


@_jit
def _build_u4(members, cols, vals, gb, trig, t4, ops, u, x):
    """build_u4's body; u, x [2, 4, 4] scratch."""
    for t in ops:
        for k in range(trig.shape[2]):
            u[:] = 0.0
            for r in range(4):
                u[0, r, r] = 1.0
            for j in range(members.shape[1]):
                row = members[t, j]
                if row == -1:
                    break
                _gate4_left(u, x, cols, vals, t, j, row, gb[t, j], trig, k, False)
                u, x = x, u
            for ri in range(2):
                for r in range(4):
                    for c in range(4):
                        t4[t, ri, r, c, k] = u[ri, r, c]


@_alloc
def grad_u4(members, cols, vals, ga, gb, trig, g4, dtheta, ops):
    """d(loss)/d(theta) [A, N] added from the cotangents G [N4, 2, 4, 4, N] of the 4x4 ops
    in `ops` (as grad_u2: 2 Re sum (S^T G P^T) * G_j', S the gates after member j, P those
    before; constant members have no angle). Arguments as in build_u4, ga the gates'
    angle multipliers."""
    kmax = members.shape[1]
    _grad_u4(members, cols, vals, ga, gb, trig, g4, dtheta, ops,
             np.empty((kmax, 2, 4, 4), g4.dtype), np.empty((2, 4, 4), g4.dtype),
             np.empty((2, 4, 4), g4.dtype))


@_jit
def _grad_u4(members, cols, vals, ga, gb, trig, g4, dtheta, ops, pre, w, x):
    """grad_u4's body; scratch pre [K, 2, 4, 4] (P_j per member), w and x [2, 4, 4]."""
    kmax = members.shape[1]
    for t in ops:
        for k in range(trig.shape[2]):
            m = 0
            for j in range(kmax):
                if members[t, j] == -1:
                    break
                if j == 0:
                    pre[0] = 0.0
                    for r in range(4):
                        pre[0, 0, r, r] = 1.0
                else:
                    _gate4_left(pre[j - 1], pre[j], cols, vals, t, j - 1, members[t, j - 1],
                                gb[t, j - 1], trig, k, False)
                m += 1
            for ri in range(2):
                for r in range(4):
                    for c in range(4):
                        w[ri, r, c] = g4[t, ri, r, c, k]
            for j in range(m - 1, -1, -1):
                row = members[t, j]
                if row >= 0:
                    dtheta[row, k] += _gate4_grad(w, pre[j], cols, vals, t, j, ga[t, j],
                                                  gb[t, j], trig, row, k)
                _gate4_left(w, x, cols, vals, t, j, row, gb[t, j], trig, k, True)
                w, x = x, w


@_inline
def _gate4_grad(w, p, cols, vals, t, j, a, b, trig, row, k):
    """2 Re sum_cd X_cd G'_cd for one sample, X = W P^T (W, P [2, 4, 4]) and G' the
    derivative in th of G = e^{i b th} [c I - i s Q] (member j of op t, Q monomial):
    G' = e^{i b th} [(dc + i b c) I + (b s - i ds) Q], so only X's trace and the entries
    X[r, cols[r]] are needed."""
    t_r = t_i = s_r = s_i = 0.0
    for r in range(4):
        q = cols[t, j, r]
        vr, vi = vals[t, j, 0, r], vals[t, j, 1, r]
        for e in range(4):
            wr, wi = w[0, r, e], w[1, r, e]
            pr, pi = p[0, r, e], p[1, r, e]
            t_r += wr * pr - wi * pi
            t_i += wr * pi + wi * pr
            pr, pi = p[0, q, e], p[1, q, e]
            xr, xi = wr * pr - wi * pi, wr * pi + wi * pr
            s_r += vr * xr - vi * xi
            s_i += vr * xi + vi * xr
    ck, sk = trig[0, row, k], trig[1, row, k]
    dc, ds = -0.5 * a * sk, 0.5 * a * ck
    zr = dc * t_r - b * ck * t_i + b * sk * s_r + ds * s_i
    zi = dc * t_i + b * ck * t_r + b * sk * s_i - ds * s_r
    return 2.0 * (trig[2, row, k] * zr - trig[3, row, k] * zi)
