"""The host engine's loops as XLA FFI handlers: numba C callbacks that XLA:CPU calls in the
compiled program, with no Python (a `jax.pure_callback` cost 0.25-2 ms per call here).

A handler reads XLA's call frame (xla/ffi/api/c_api.h: the frame, its argument and result
lists, each buffer's data pointer and dims) through raw 64-bit words, answers XLA's
metadata query (API version 0.1), and runs host_kernels on the buffers. Operands come
vmapped with every leading axis broadcast (`vmap_method="broadcast_all"`): the handler
folds those axes into the samples axis (one long row per amplitude, as the loops want)
and unfolds the results. The plan's static arrays travel as operands, so one handler
serves every circuit; one handler per real dtype (float32, float64).

Forward target, args: ints [7 + 4 n_ops + P 2^n + 2 N2 K + N2 + 5 N4 K4 + N4] (n, n_ops,
P, N2, K, N4, K4, program, perms, the 2x2 ops' members, Paulis and shared-op flags, the
4x4 ops' members, generator columns and shared-op flags), reals [R 2^n + 2 N2 K + 10 N4 K4]
(signs, 2x2 gate a, b, 4x4 generator values, gate a, b), trig_s [..., 4, As, B] (the
per-sample angle rows' cos/sin, see host_engine), trig_h [..., 4, Ah] (the shared rows');
results: readouts [..., B, R], psi [..., 2, 2^n, B]. Backward target, args: the same four,
psi, ct [..., B, R]; results: d/d(angle) of the per-sample rows [..., As, B] and of the
shared rows [..., Ah] (summed over the samples). Every op's matrix is built here from its
gates' trig, a shared op's once per problem.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numba as nb
import numpy as np
from numba import carray, types
from numba.core import cgutils
from numba.extending import intrinsic

from qrl.quantum.engines import host_kernels as hk

_jit = nb.njit(cache=True, nogil=True)


@intrinsic
def _ptr(typingctx, addr):
    """An int64 address as a void pointer."""
    sig = types.voidptr(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return sig, codegen


@_jit
def _answer_metadata(frame) -> bool:
    """Fill XLA's metadata query (API version 0.1, no traits) if this call is one."""
    w = carray(frame, (22,), np.int64)
    ext = w[1]
    while ext != 0:
        e = carray(_ptr(ext), (4,), np.int64)
        if (e[1] & 0xFFFFFFFF) == 1:  # XLA_FFI_Extension_Metadata
            m = carray(_ptr(e[3]), (9,), np.int32)
            m[6], m[7], m[8] = 0, 1, 0
            return True
        ext = e[2]
    return False


@_jit
def _buffer(frame, results, i, like):
    """Buffer i of the call's arguments (or results): flat data (dtype of `like`) and dims."""
    w = carray(frame, (22,), np.int64)
    n = w[12] if results else w[7]
    lst = carray(_ptr(w[14] if results else w[9]), (n,), np.int64)
    b = carray(_ptr(lst[i]), (6,), np.int64)
    rank = b[4]
    dims = carray(_ptr(b[5]), (rank,), np.int64).copy() if rank else np.zeros(0, np.int64)
    size = 1
    for k in range(rank):
        size *= dims[k]
    if size == 0:
        return np.zeros(0, like.dtype), dims
    return carray(_ptr(b[3]), (size,), like.dtype), dims


@_jit
def _lead(dims, core):
    """The product of the leading (vmapped) axes of a buffer with `core` trailing axes."""
    n = 1
    for k in range(dims.shape[0] - core):
        n *= dims[k]
    return n


@_jit
def _fold(x, n_lead, inner, n_b):
    """[L, inner, B] flat -> [inner, L x B]: the problems' samples side by side."""
    out = np.empty((inner, n_lead * n_b), x.dtype)
    v = x.reshape(n_lead, inner, n_b)
    for ell in range(n_lead):
        out[:, ell * n_b:(ell + 1) * n_b] = v[ell]
    return out


@_jit
def _unfold(y, n_lead, inner, n_b, out):
    """Inverse of _fold into flat `out` [L, inner, B]."""
    v = out.reshape(n_lead, inner, n_b)
    for ell in range(n_lead):
        v[ell] = y[:, ell * n_b:(ell + 1) * n_b]


@_jit
def _plan(frame, like):
    """The static plan from the first two arguments (their first vmapped copy)."""
    ints, _ = _buffer(frame, False, 0, np.empty(0, np.int32))
    reals, _ = _buffer(frame, False, 1, like)
    n, n_ops, n_perm, n2, kmax, n4, k4 = (ints[0], ints[1], ints[2], ints[3], ints[4],
                                          ints[5], ints[6])
    d = 1 << n
    o = 7
    program = ints[o:o + 4 * n_ops].astype(np.int64).reshape(n_ops, 4)
    o += 4 * n_ops
    perms = ints[o:o + n_perm * d].astype(np.int64).reshape(n_perm, d)
    o += n_perm * d
    members = ints[o:o + n2 * kmax].astype(np.int64).reshape(n2, kmax)
    o += n2 * kmax
    paulis = ints[o:o + n2 * kmax].astype(np.int64).reshape(n2, kmax)
    o += n2 * kmax
    shared = ints[o:o + n2].astype(np.int64)
    o += n2
    members4 = ints[o:o + n4 * k4].astype(np.int64).reshape(n4, k4)
    o += n4 * k4
    cols = ints[o:o + 4 * n4 * k4].astype(np.int64).reshape(n4, k4, 4)
    o += 4 * n4 * k4
    shared4 = ints[o:o + n4].astype(np.int64)
    m2, m4 = n2 * kmax, n4 * k4
    n_r = (reals.shape[0] // _lead_count(frame, 1) - 2 * m2 - 10 * m4) // d
    signs = reals[:n_r * d].copy().reshape(d, n_r)
    o = n_r * d
    ga = reals[o:o + m2].astype(np.float64).reshape(n2, kmax)
    gb = reals[o + m2:o + 2 * m2].astype(np.float64).reshape(n2, kmax)
    o += 2 * m2
    vals = reals[o:o + 8 * m4].copy().reshape(n4, k4, 2, 4)
    o += 8 * m4
    ga4 = reals[o:o + m4].astype(np.float64).reshape(n4, k4)
    gb4 = reals[o + m4:o + 2 * m4].astype(np.float64).reshape(n4, k4)
    inverses = np.empty_like(perms)
    for t in range(n_perm):
        for i in range(d):
            inverses[t, perms[t, i]] = i
    per, sh = _op_split(shared)
    per4, sh4 = _op_split(shared4)
    u2 = (members, paulis, per, sh, ga, gb)
    u4 = (members4, per4, sh4, cols, vals, ga4, gb4)
    return n, program, perms, inverses, u2, u4, signs


@_jit
def _lead_count(frame, i):
    """How many vmapped copies argument i (a static vector) has."""
    _, dims = _buffer(frame, False, i, np.empty(0, np.int8))
    return _lead(dims, 1)


@_jit
def _inputs(frame, like):
    """The per-sample trig [4, As, N] with the vmapped axes folded (N = L x B), and the
    problems' trig [4, As + Ah, L]: the shared rows (As, As + Ah] from the shared trig
    [..., 4, Ah], the per-sample rows left zero (the shared ops do not read them)."""
    trig, dt = _buffer(frame, False, 2, like)
    n_b = dt[dt.shape[0] - 1]
    n_lead = _lead(dt, 3)
    a_s = dt[dt.shape[0] - 2]
    trig = _fold(trig, n_lead, 4 * a_s, n_b).reshape(4, a_s, n_lead * n_b)
    th, dh = _buffer(frame, False, 3, like)
    a_h = dh[dh.shape[0] - 1]
    th = th.reshape(n_lead, 4, a_h)
    trig_l = np.zeros((4, a_s + a_h, n_lead), like.dtype)
    for i in range(4):
        for r in range(a_h):
            for ell in range(n_lead):
                trig_l[i, a_s + r, ell] = th[ell, i, r]
    return trig, trig_l, n_lead, n_b


@_jit
def _op_split(shared):
    """The indices of the per-sample 2x2 ops and of the shared ones."""
    n_h = 0
    for t in range(shared.shape[0]):
        if shared[t]:
            n_h += 1
    per = np.empty(shared.shape[0] - n_h, np.int64)
    sh = np.empty(n_h, np.int64)
    i = j = 0
    for t in range(shared.shape[0]):
        if shared[t]:
            sh[j] = t
            j += 1
        else:
            per[i] = t
            i += 1
    return per, sh


@_jit
def _broadcast(h, t2, sh, n_lead, n_b):
    """t2[t, ..., problem's samples] = h[t, ..., problem] for the shared ops t in sh."""
    for t in sh:
        for i in range(h.shape[1]):
            for ell in range(n_lead):
                v = h[t, i, ell]
                for b in range(ell * n_b, (ell + 1) * n_b):
                    t2[t, i, b] = v


@_jit
def _problem_sums(g, sh, n_lead, n_b):
    """h[t, ..., problem] = the sum over the problem's samples of g[t, ...] (t in sh)."""
    h = np.zeros((g.shape[0], g.shape[1], n_lead), g.dtype)
    for t in sh:
        for i in range(g.shape[1]):
            for ell in range(n_lead):
                acc = 0.0
                for b in range(ell * n_b, (ell + 1) * n_b):
                    acc += g[t, i, b]
                h[t, i, ell] = acc
    return h


@_jit
def _tables(u2, u4, trig, trig_l, n_lead, n_b, like):
    """Every op's matrices: 2x2 [N2, 2, 2, 2, N] and 4x4 [N4, 2, 4, 4, N] (op, re/im, row,
    col); a shared op's built once per problem (from trig_l) and copied to its samples."""
    members, paulis, per, sh, ga, gb = u2
    members4, per4, sh4, cols, vals, ga4, gb4 = u4
    n2, n4, n_s = members.shape[0], members4.shape[0], trig.shape[2]
    t2 = np.empty((n2, 2, 2, 2, n_s), like.dtype)
    hk.build_u2(members, gb, paulis, trig, t2, per)
    h = np.empty((n2, 2, 2, 2, n_lead), like.dtype)
    hk.build_u2(members, gb, paulis, trig_l, h, sh)
    _broadcast(h.reshape(n2, 8, n_lead), t2.reshape(n2, 8, n_s), sh, n_lead, n_b)
    t4 = np.empty((n4, 2, 4, 4, n_s), like.dtype)
    hk.build_u4(members4, cols, vals, gb4, trig, t4, per4)
    h4 = np.empty((n4, 2, 4, 4, n_lead), like.dtype)
    hk.build_u4(members4, cols, vals, gb4, trig_l, h4, sh4)
    _broadcast(h4.reshape(n4, 32, n_lead), t4.reshape(n4, 32, n_s), sh4, n_lead, n_b)
    return t2, t4


@_jit
def _angle_grads(u2, u4, trig, trig_l, g2, g4, n_lead, n_b):
    """d/d(angle rows): the per-sample rows [As, N] from the per-sample ops, the shared
    rows per problem [A, L] (rows below As zero) from the shared ops, whose cotangents are
    summed over each problem's samples first."""
    members, paulis, per, sh, ga, gb = u2
    members4, per4, sh4, cols, vals, ga4, gb4 = u4
    n2, n4, n_s = members.shape[0], members4.shape[0], trig.shape[2]
    dtheta = np.zeros((trig.shape[1], n_s), g2.dtype)
    hk.grad_u2(members, ga, gb, paulis, trig, g2, dtheta, per)
    hk.grad_u4(members4, cols, vals, ga4, gb4, trig, g4, dtheta, per4)
    dth_l = np.zeros((trig_l.shape[1], n_lead), g2.dtype)
    h = _problem_sums(g2.reshape(n2, 8, n_s), sh, n_lead, n_b).reshape(n2, 2, 2, 2, n_lead)
    hk.grad_u2(members, ga, gb, paulis, trig_l, h, dth_l, sh)
    h4 = _problem_sums(g4.reshape(n4, 32, n_s), sh4, n_lead, n_b).reshape(
        n4, 2, 4, 4, n_lead)
    hk.grad_u4(members4, cols, vals, ga4, gb4, trig_l, h4, dth_l, sh4)
    return dtheta, dth_l


@_jit
def forward_frame(frame, like):
    """The forward target's body (see the module docstring)."""
    n, program, perms, inverses, u2, u4, signs = _plan(frame, like)
    trig, trig_l, n_lead, n_b = _inputs(frame, like)
    d, n_r, n_s = 1 << n, signs.shape[1], n_lead * n_b
    t2, t4 = _tables(u2, u4, trig, trig_l, n_lead, n_b, like)
    psi = np.empty((2, d, n_s), like.dtype)
    out = np.empty((n_r, n_s), like.dtype)
    hk.forward(program, n, perms, inverses, t2, t4, signs, psi, out)
    readouts, _ = _buffer(frame, True, 0, like)
    r = readouts.reshape(n_lead, n_b, n_r)
    for ell in range(n_lead):
        for b in range(n_b):
            for k in range(n_r):
                r[ell, b, k] = out[k, ell * n_b + b]
    psi_out, _ = _buffer(frame, True, 1, like)
    _unfold(psi.reshape(2 * d, n_s), n_lead, 2 * d, n_b, psi_out)


@_jit
def backward_frame(frame, like):
    """The backward target's body (see the module docstring)."""
    n, program, perms, inverses, u2, u4, signs = _plan(frame, like)
    trig, trig_l, n_lead, n_b = _inputs(frame, like)
    d, n_r, n_s = 1 << n, signs.shape[1], n_lead * n_b
    psi_in, _ = _buffer(frame, False, 4, like)
    psi = _fold(psi_in, n_lead, 2 * d, n_b).reshape(2, d, n_s)
    ct_in, _ = _buffer(frame, False, 5, like)
    c = ct_in.reshape(n_lead, n_b, n_r)
    ct = np.empty((n_r, n_s), like.dtype)
    for ell in range(n_lead):
        for b in range(n_b):
            for k in range(n_r):
                ct[k, ell * n_b + b] = c[ell, b, k]
    t2, t4 = _tables(u2, u4, trig, trig_l, n_lead, n_b, like)
    g2 = np.zeros_like(t2)
    g4 = np.zeros_like(t4)
    hk.backward(program, n, perms, inverses, t2, t4, signs, psi, ct, g2, g4)
    dtheta, dth_l = _angle_grads(u2, u4, trig, trig_l, g2, g4, n_lead, n_b)
    out0, _ = _buffer(frame, True, 0, like)
    _unfold(dtheta, n_lead, trig.shape[1], n_b, out0)
    out1, _ = _buffer(frame, True, 1, like)
    a_s, a_h = trig.shape[1], trig_l.shape[1] - trig.shape[1]
    dh = out1.reshape(n_lead, a_h)
    for ell in range(n_lead):
        for r in range(a_h):
            dh[ell, r] = dth_l[a_s + r, ell]


_SIG = types.voidptr(types.voidptr)
# One entry point per (target, dtype), spelled out: the dtype must be a compile-time
# constant of the body, and numba caches only module-level functions.


def forward_f32(frame):
    if not _answer_metadata(frame):
        forward_frame(frame, np.empty(0, np.float32))
    return _ptr(0)


def forward_f64(frame):
    if not _answer_metadata(frame):
        forward_frame(frame, np.empty(0, np.float64))
    return _ptr(0)


def backward_f32(frame):
    if not _answer_metadata(frame):
        backward_frame(frame, np.empty(0, np.float32))
    return _ptr(0)


def backward_f64(frame):
    if not _answer_metadata(frame):
        backward_frame(frame, np.empty(0, np.float64))
    return _ptr(0)


_HANDLERS = {("forward", np.dtype(np.float32)): forward_f32,
             ("forward", np.dtype(np.float64)): forward_f64,
             ("backward", np.dtype(np.float32)): backward_f32,
             ("backward", np.dtype(np.float64)): backward_f64}
_COMPILED: dict = {}


def handler(kind: str, real) -> tuple[str, int]:
    """The target name and C address of one handler, compiled (or loaded from numba's
    cache) on first use: the first compile of a dtype's pair takes minutes on a small CPU,
    later processes load it in seconds."""
    key = (kind, np.dtype(real))
    if key not in _COMPILED:
        _COMPILED[key] = nb.cfunc(_SIG, cache=True)(_HANDLERS[key])
    fn = _HANDLERS[key]
    return f"qrl_host_{fn.__name__}", _COMPILED[key].address


def kernels_digest() -> str:
    """A hash of host_kernels.py, whose loops this module's cached handlers embed."""
    return hashlib.sha256(Path(hk.__file__).read_bytes()).hexdigest()[:16]


def cache_folder() -> Path:
    """Where numba caches this module: the folder numba itself picks (in-tree,
    NUMBA_CACHE_DIR or the user's cache), else the in-tree guess."""
    try:
        from numba.core.caching import CacheImpl

        for locator in CacheImpl._locator_classes:
            found = locator.from_function(forward_f32, __file__)
            if found is not None:
                return Path(found.get_cache_path())
    except Exception:  # a numba without these internals
        pass
    return Path(__file__).parent / "__pycache__"


def drop_stale_cache(folder: Path, digest: str) -> bool:
    """Numba checks a cached function against its own file only, so this module's cached
    handlers would outlive an edit of host_kernels.py. The cache carries the kernels'
    hash; on a mismatch its host_ffi entries are removed (rebuilt on first use). True if
    it removed them."""
    stamp = folder / "host_ffi.kernels-hash"
    try:
        if stamp.exists() and stamp.read_text() == digest:
            return False
        for f in [*folder.glob("host_ffi.*.nbi"), *folder.glob("host_ffi.*.nbc")]:
            f.unlink(missing_ok=True)
        folder.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
        return True
    except OSError:  # a read-only cache: numba then compiles in memory anyway
        return False


drop_stale_cache(cache_folder(), kernels_digest())
