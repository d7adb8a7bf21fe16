"""Compiled CPU loops (numba) for small statevectors: a whole batch through a list of ops.

The states of a batch of N samples are two real arrays re, im [2^n, N], the samples on the
fast axis, so that every innermost loop runs over samples and compiles to vector
instructions (each loop is a function of separate 1-D rows: LLVM then checks their
overlap once and vectorises; loops over rows of one 2-D array it leaves scalar). An op is
a row of `program` [n_ops, 4] = (kind, qubit a, qubit b, table index):

    U2    2x2 on qubit a:                     table re/im [N2, 2, 2, N], one per sample
    U4    4x4 on qubits (a, b), a the high bit: table re/im [N4, 4, 4, N]
    PERM  amplitudes permuted, new = old[perm]: perms [P, 2^n]

Qubit 0 is the most significant bit of an amplitude's index (as everywhere in qrl). A matrix
shared by the batch is given once per sample too (broadcast by the caller): the loops then
have one shape, and the samples of several problems (seeds vmapped together) form one long
row, which is what makes the loops fast (a 32-sample row is mostly loop overhead).

`forward` gives the readouts and the final states; `backward` runs the adjoint sweep
(Jones & Gacon 2020: undo psi, take the op's cotangent, undo lambda, op by op in reverse)
and gives each matrix's cotangent G[r, c] = sum over the op's other qubits of
conj(lambda)[r] psi[c], per sample.
"""

from __future__ import annotations

import numba as nb
import numpy as np

U2, U4, PERM = 0, 1, 2

_jit = nb.njit(cache=True, nogil=True)
_rows = nb.njit(cache=True, nogil=True, fastmath={"contract"})  # leaf loops: FMAs


@_rows
def _u2_block(x0r, x0i, x1r, x1i, ar, ai, br, bi, cr, ci, dr, di):
    """[x0; x1] <- [[a, b], [c, d]] [x0; x1] per sample. x*: [s, N] (s rows of N samples);
    entries [N]."""
    for j in range(x0r.shape[0]):
        for k in range(x0r.shape[1]):
            xr, xi, yr, yi = x0r[j, k], x0i[j, k], x1r[j, k], x1i[j, k]
            x0r[j, k] = ar[k] * xr - ai[k] * xi + br[k] * yr - bi[k] * yi
            x0i[j, k] = ar[k] * xi + ai[k] * xr + br[k] * yi + bi[k] * yr
            x1r[j, k] = cr[k] * xr - ci[k] * xi + dr[k] * yr - di[k] * yi
            x1i[j, k] = cr[k] * xi + ci[k] * xr + dr[k] * yi + di[k] * yr


@_rows
def _u2c_block(x0r, x0i, x1r, x1i, ar, ai, br, bi, cr, ci, dr, di):
    """As _u2_block with every entry conjugated (the adjoint, given transposed entries)."""
    for j in range(x0r.shape[0]):
        for k in range(x0r.shape[1]):
            xr, xi, yr, yi = x0r[j, k], x0i[j, k], x1r[j, k], x1i[j, k]
            x0r[j, k] = ar[k] * xr + ai[k] * xi + br[k] * yr + bi[k] * yi
            x0i[j, k] = ar[k] * xi - ai[k] * xr + br[k] * yi - bi[k] * yr
            x1r[j, k] = cr[k] * xr + ci[k] * xi + dr[k] * yr + di[k] * yi
            x1i[j, k] = cr[k] * xi - ci[k] * xr + dr[k] * yi - di[k] * yr


@_jit
def _u2(re, im, n, q, mr, mi, dag):
    """State <- M (or M^dagger) on qubit q; M re/im [2, 2, N]. The amplitudes with qubit q
    at 0 come in 2^q runs of s = 2^(n-1-q) consecutive rows, each followed by its partner
    run (q at 1): one call per run."""
    s = 1 << (n - 1 - q)
    if dag:
        e = (mr[0, 0], mi[0, 0], mr[1, 0], mi[1, 0], mr[0, 1], mi[0, 1], mr[1, 1], mi[1, 1])
    else:
        e = (mr[0, 0], mi[0, 0], mr[0, 1], mi[0, 1], mr[1, 0], mi[1, 0], mr[1, 1], mi[1, 1])
    for h in range(0, re.shape[0], 2 * s):
        if dag:
            _u2c_block(re[h:h + s], im[h:h + s], re[h + s:h + 2 * s], im[h + s:h + 2 * s], *e)
        else:
            _u2_block(re[h:h + s], im[h:h + s], re[h + s:h + 2 * s], im[h + s:h + 2 * s], *e)


@_rows
def _u4_row(tr, ti, e0r, e0i, e1r, e1i, e2r, e2i, e3r, e3i,
            x0r, x0i, x1r, x1i, x2r, x2i, x3r, x3i):
    """t = sum_c e_c x_c per sample: one output row of a 4x4 op; [N] rows. Summed in
    the order of a running sum over c (the rounding of the loops before)."""
    for k in range(tr.shape[0]):
        tr[k] = (((e0r[k] * x0r[k] - e0i[k] * x0i[k]) + (e1r[k] * x1r[k] - e1i[k] * x1i[k]))
                 + (e2r[k] * x2r[k] - e2i[k] * x2i[k])) + (e3r[k] * x3r[k] - e3i[k] * x3i[k])
        ti[k] = (((e0r[k] * x0i[k] + e0i[k] * x0r[k]) + (e1r[k] * x1i[k] + e1i[k] * x1r[k]))
                 + (e2r[k] * x2i[k] + e2i[k] * x2r[k])) + (e3r[k] * x3i[k] + e3i[k] * x3r[k])


@_rows
def _u4c_row(tr, ti, e0r, e0i, e1r, e1i, e2r, e2i, e3r, e3i,
             x0r, x0i, x1r, x1i, x2r, x2i, x3r, x3i):
    """As _u4_row with every entry conjugated."""
    for k in range(tr.shape[0]):
        tr[k] = (((e0r[k] * x0r[k] + e0i[k] * x0i[k]) + (e1r[k] * x1r[k] + e1i[k] * x1i[k]))
                 + (e2r[k] * x2r[k] + e2i[k] * x2i[k])) + (e3r[k] * x3r[k] + e3i[k] * x3i[k])
        ti[k] = (((e0r[k] * x0i[k] - e0i[k] * x0r[k]) + (e1r[k] * x1i[k] - e1i[k] * x1r[k]))
                 + (e2r[k] * x2i[k] - e2i[k] * x2r[k])) + (e3r[k] * x3i[k] - e3i[k] * x3r[k])


@_jit
def _quads(d, n, qa, qb):
    """The [d/4, 4] amplitude indices of every 4x4 group on qubits (qa, qb), qa high."""
    sa, sb = 1 << (n - 1 - qa), 1 << (n - 1 - qb)
    out = np.empty((d // 4, 4), np.int64)
    k = 0
    for i in range(d):
        if i & sa or i & sb:
            continue
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = i, i | sb, i | sa, i | sa | sb
        k += 1
    return out


@_jit
def _u4(re, im, n, qa, qb, mr, mi, dag, tr, ti):
    """State <- M (or M^dagger) on qubits (qa, qb); M re/im [4, 4, N]; tr, ti [4, N]."""
    groups = _quads(re.shape[0], n, qa, qb)
    for k in range(groups.shape[0]):
        i0, i1, i2, i3 = groups[k, 0], groups[k, 1], groups[k, 2], groups[k, 3]
        for r in range(4):
            if dag:
                _u4c_row(tr[r], ti[r], mr[0, r], mi[0, r], mr[1, r], mi[1, r], mr[2, r],
                         mi[2, r], mr[3, r], mi[3, r], re[i0], im[i0], re[i1], im[i1],
                         re[i2], im[i2], re[i3], im[i3])
            else:
                _u4_row(tr[r], ti[r], mr[r, 0], mi[r, 0], mr[r, 1], mi[r, 1], mr[r, 2],
                        mi[r, 2], mr[r, 3], mi[r, 3], re[i0], im[i0], re[i1], im[i1],
                        re[i2], im[i2], re[i3], im[i3])
        for r, i in enumerate((i0, i1, i2, i3)):
            re[i] = tr[r]
            im[i] = ti[r]


@_rows
def _copy_row(dst, src):
    for k in range(dst.shape[0]):
        dst[k] = src[k]


@_jit
def _permute(x, perm, dag, scratch):
    """x <- x[perm] (dag: the inverse, x[perm] <- x) in place, cycle by cycle: each moved
    row is copied once (fixed rows, half of a CNOT's, not at all); scratch [>= 2^n, N]."""
    d = x.shape[0]
    p = perm
    if dag:
        p = np.empty(d, np.int64)
        for i in range(d):
            p[perm[i]] = i
    done = np.zeros(d, np.bool_)
    tmp = scratch[0]
    for i in range(d):
        if done[i] or p[i] == i:
            continue
        _copy_row(tmp, x[i])
        j = i
        while True:
            done[j] = True
            k = p[j]
            if k == i:
                _copy_row(x[j], tmp)
                break
            _copy_row(x[j], x[k])
            j = k


@_jit
def _apply(re, im, n, op, t2r, t2i, t4r, t4i, perms, dag, scratch):
    """One op of the program on the state (its adjoint if `dag`)."""
    kind, qa, qb, t = op[0], op[1], op[2], op[3]
    if kind == U2:
        _u2(re, im, n, qa, t2r[t], t2i[t], dag)
    elif kind == U4:
        _u4(re, im, n, qa, qb, t4r[t], t4i[t], dag, scratch[:4], scratch[4:8])
    else:
        _permute(re, perms[t], dag, scratch)
        _permute(im, perms[t], dag, scratch)


@_rows
def _outer2_block(g0r, g0i, g1r, g1i, lr, li, p0r, p0i, p1r, p1i):
    """g_c += sum over the s rows of conj(l) p_c per sample, c = 0, 1; l, p [s, N], g [N]."""
    for j in range(lr.shape[0]):
        for k in range(lr.shape[1]):
            a, b = lr[j, k], li[j, k]
            g0r[k] += a * p0r[j, k] + b * p0i[j, k]
            g0i[k] += a * p0i[j, k] - b * p0r[j, k]
            g1r[k] += a * p1r[j, k] + b * p1i[j, k]
            g1i[k] += a * p1i[j, k] - b * p1r[j, k]


@_rows
def _outer4(g0r, g0i, g1r, g1i, g2r, g2i, g3r, g3i, lr, li,
            p0r, p0i, p1r, p1i, p2r, p2i, p3r, p3i):
    """g_c += conj(l) p_c per sample for c = 0..3 (one row of a 4x4 op's cotangent)."""
    for k in range(lr.shape[0]):
        a, b = lr[k], li[k]
        g0r[k] += a * p0r[k] + b * p0i[k]
        g0i[k] += a * p0i[k] - b * p0r[k]
        g1r[k] += a * p1r[k] + b * p1i[k]
        g1i[k] += a * p1i[k] - b * p1r[k]
        g2r[k] += a * p2r[k] + b * p2i[k]
        g2i[k] += a * p2i[k] - b * p2r[k]
        g3r[k] += a * p3r[k] + b * p3i[k]
        g3i[k] += a * p3i[k] - b * p3r[k]


@_jit
def _cotangent(lr, li, pr, pi, n, op, g2r, g2i, g4r, g4i):
    """Add conj(lambda)[r] psi[c], over the op's other qubits, into its cotangent."""
    kind, qa, qb, t = op[0], op[1], op[2], op[3]
    d = lr.shape[0]
    if kind == U2:
        s = 1 << (n - 1 - qa)
        gr, gi = g2r[t], g2i[t]
        for h in range(0, d, 2 * s):
            p0r, p0i, p1r, p1i = pr[h:h + s], pi[h:h + s], pr[h + s:h + 2 * s], pi[h + s:h + 2 * s]
            for r in range(2):
                a = h + r * s
                _outer2_block(gr[r, 0], gi[r, 0], gr[r, 1], gi[r, 1], lr[a:a + s], li[a:a + s],
                              p0r, p0i, p1r, p1i)
    elif kind == U4:
        groups = _quads(d, n, qa, qb)
        gr, gi = g4r[t], g4i[t]
        for k in range(groups.shape[0]):
            i0, i1, i2, i3 = groups[k, 0], groups[k, 1], groups[k, 2], groups[k, 3]
            for r in range(4):
                a = groups[k, r]
                _outer4(gr[r, 0], gi[r, 0], gr[r, 1], gi[r, 1], gr[r, 2], gi[r, 2], gr[r, 3],
                        gi[r, 3], lr[a], li[a], pr[i0], pi[i0], pr[i1], pi[i1], pr[i2],
                        pi[i2], pr[i3], pi[i3])


@_jit
def _probs_readouts(re, im, signs, out):
    """out[r, k] = sum_i signs[i, r] |psi_i[k]|^2; re, im [2^n, N], out [R, N]."""
    out[:] = 0.0
    p = np.empty(re.shape[1], re.dtype)
    for i in range(re.shape[0]):
        _square_rows(p, re[i], im[i])
        for r in range(signs.shape[1]):
            _axpy_rows(out[r], signs[i, r], p)


@_rows
def _square_rows(p, xr, xi):
    for k in range(p.shape[0]):
        p[k] = xr[k] * xr[k] + xi[k] * xi[k]


@_rows
def _axpy_rows(y, a, x):
    for k in range(y.shape[0]):
        y[k] += a * x[k]


@_jit
def forward(program, n, perms, t2r, t2i, t4r, t4i, signs, re, im, readouts):
    """Run every sample from |0...0>: final states into re, im [2^n, N] and readouts
    [R, N] = sum_i signs[i, r] |psi_i|^2."""
    d, n_s = re.shape
    scratch = np.empty((max(d, 8), n_s), re.dtype)
    re[:] = 0.0
    im[:] = 0.0
    re[0, :] = 1.0
    for o in range(program.shape[0]):
        _apply(re, im, n, program[o], t2r, t2i, t4r, t4i, perms, False, scratch)
    _probs_readouts(re, im, signs, readouts)


@_jit
def backward(program, n, perms, t2r, t2i, t4r, t4i, signs, psi_re, psi_im, ct,
             g2r, g2i, g4r, g4i):
    """The adjoint sweep from the final states psi [2^n, N] and the readouts' cotangent
    ct [R, N]; the matrices' cotangents are added into g2*, g4* (zeros on entry)."""
    d, n_s = psi_re.shape
    scratch = np.empty((max(d, 8), n_s), psi_re.dtype)
    pr, pi = psi_re.copy(), psi_im.copy()
    lr = np.empty_like(pr)
    li = np.empty_like(pi)
    w = np.empty(n_s, pr.dtype)
    for i in range(d):
        w[:] = 0.0
        for r in range(signs.shape[1]):
            _axpy_rows(w, signs[i, r], ct[r])
        _times_rows(lr[i], w, pr[i])
        _times_rows(li[i], w, pi[i])
    for o in range(program.shape[0] - 1, -1, -1):
        op = program[o]
        _apply(pr, pi, n, op, t2r, t2i, t4r, t4i, perms, True, scratch)
        _cotangent(lr, li, pr, pi, n, op, g2r, g2i, g4r, g4i)
        _apply(lr, li, n, op, t2r, t2i, t4r, t4i, perms, True, scratch)


@_rows
def _times_rows(out, a, x):
    for k in range(out.shape[0]):
        out[k] = a[k] * x[k]


@_rows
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
def build_u2(members, gb, gp, trig, t2r, t2i, ops):
    """The matrix per sample of each 2x2 op t in `ops`, the product of its member gates
    (member 0 first): members [N2, K] (rows of the angle table, -1 pads), gb [N2, K] the
    gates' phase multipliers, gp [N2, K] their Pauli (0, 1, 2); trig [4, A, N] = cos, sin
    of (a th / 2) and cos, sin of (b th) per angle row; into t2r, t2i [N2, 2, 2, N]."""
    for t in ops:
        ur, ui = t2r[t], t2i[t]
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


@_rows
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


@_jit
def grad_u2(members, ga, gb, gp, trig, g2r, g2i, dtheta, ops):
    """d(loss)/d(theta) [A, N] added from the cotangents G [N2, 2, 2, N] of the 2x2 ops in
    `ops` (the sweep's sum of conj(lambda) psi^T; trig as in build_u2). For member j of
    U = G_K ... G_1 with S the gates after it and P those before: 2 Re sum (S^T G P^T) * G_j'
    (JAX's unconjugated cotangent pairing); W = S^T G runs from G down the members."""
    kmax, n_s = members.shape[1], trig.shape[2]
    pre = np.empty((kmax, 2, 2, 2, n_s), g2r.dtype)  # [j, re/im, 2, 2, N]: P_j
    w = np.empty((2, 2, 2, n_s), g2r.dtype)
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
                pre[j] = pre[j - 1]
                r = members[t, j - 1]
                q = pre[j]
                _gate_left(q[0, 0, 0], q[1, 0, 0], q[0, 0, 1], q[1, 0, 1], q[0, 1, 0],
                           q[1, 1, 0], q[0, 1, 1], q[1, 1, 1], gp[t, j - 1], gb[t, j - 1],
                           trig[0, r], trig[1, r], trig[2, r], trig[3, r], False)
            m += 1
        w[0] = g2r[t]
        w[1] = g2i[t]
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
