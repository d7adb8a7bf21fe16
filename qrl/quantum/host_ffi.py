"""The host engine's loops as XLA FFI handlers: numba C callbacks that XLA:CPU calls in the
compiled program, with no Python (a `jax.pure_callback` cost 0.25-2 ms per call here).

A handler reads XLA's call frame (xla/ffi/api/c_api.h: the frame, its argument and result
lists, each buffer's data pointer and dims) through raw 64-bit words, answers XLA's
metadata query (API version 0.1), and runs host_kernels on the buffers. Operands come
vmapped with every leading axis broadcast (`vmap_method="broadcast_all"`): the handler
folds those axes into the samples axis (one long row per amplitude, as the loops want)
and unfolds the results. The plan's static arrays travel as operands, so one handler
serves every circuit; one handler per real dtype (float32, float64).

Forward target, args: ints [5 + 4 n_ops + P 2^n + 2 N2 K + N2] (n, n_ops, P, N2, K,
program, perms, members, Paulis, shared-op flags), reals [R 2^n + 2 N2 K] (signs, gate a,
gate b), trig [..., 4, A, B], t4 [..., 2, N4, 4, 4, B]; results: readouts [..., B, R], psi
[..., 2, 2^n, B]. Backward target, args: the same four, psi, ct [..., B, R]; results:
dtheta [..., A, B], g4 [..., 2, N4, 4, 4, B] (re/im of each 4x4 matrix's cotangent,
sum over the op's other qubits of conj(lambda) psi^T; the caller doubles it for JAX).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numba as nb
import numpy as np
from numba import carray, types
from numba.core import cgutils
from numba.extending import intrinsic

from qrl.quantum import host_kernels as hk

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
    n, n_ops, n_perm, n2, kmax = ints[0], ints[1], ints[2], ints[3], ints[4]
    d = 1 << n
    o = 5
    program = ints[o:o + 4 * n_ops].astype(np.int64).reshape(n_ops, 4)
    o += 4 * n_ops
    perms = ints[o:o + n_perm * d].astype(np.int64).reshape(n_perm, d)
    o += n_perm * d
    members = ints[o:o + n2 * kmax].astype(np.int64).reshape(n2, kmax)
    o += n2 * kmax
    paulis = ints[o:o + n2 * kmax].astype(np.int64).reshape(n2, kmax)
    o += n2 * kmax
    shared = ints[o:o + n2].astype(np.int64)
    n_r = (reals.shape[0] // _lead_count(frame, 1) - 2 * n2 * kmax) // d
    signs = reals[:n_r * d].copy().reshape(d, n_r)
    ga = reals[n_r * d:n_r * d + n2 * kmax].astype(np.float64).reshape(n2, kmax)
    gb = reals[n_r * d + n2 * kmax:n_r * d + 2 * n2 * kmax].astype(np.float64).reshape(n2,
                                                                                       kmax)
    inverses = np.empty_like(perms)
    for t in range(n_perm):
        for i in range(d):
            inverses[t, perms[t, i]] = i
    return n, program, perms, inverses, members, paulis, shared, signs, ga, gb


@_jit
def _lead_count(frame, i):
    """How many vmapped copies argument i (a static vector) has."""
    _, dims = _buffer(frame, False, i, np.empty(0, np.int8))
    return _lead(dims, 1)


@_jit
def _fold_ops(x, n_lead, n_ops, inner, n_b):
    """[L, 2, n_ops, inner, B] flat -> [n_ops, 2, inner, L x B]: op-major, each op's re/im
    block contiguous, the problems' samples side by side."""
    out = np.empty((n_ops, 2, inner, n_lead * n_b), x.dtype)
    v = x.reshape(n_lead, 2, n_ops, inner, n_b)
    for t in range(n_ops):
        for ri in range(2):
            for ell in range(n_lead):
                out[t, ri, :, ell * n_b:(ell + 1) * n_b] = v[ell, ri, t]
    return out


@_jit
def _unfold_ops(y, n_lead, n_ops, inner, n_b, out):
    """Inverse of _fold_ops into flat `out` [L, 2, n_ops, inner, B]."""
    v = out.reshape(n_lead, 2, n_ops, inner, n_b)
    for t in range(n_ops):
        for ri in range(2):
            for ell in range(n_lead):
                v[ell, ri, t] = y[t, ri, :, ell * n_b:(ell + 1) * n_b]


@_jit
def _inputs(frame, like):
    """trig [4, A, N] and the 4x4 matrices t4 [N4, 2, 4, 4, N] (op, re/im, row, col) with
    the vmapped axes folded (N = L x B)."""
    trig, dt = _buffer(frame, False, 2, like)
    t4, d4 = _buffer(frame, False, 3, like)
    n_b = dt[dt.shape[0] - 1]
    n_lead = _lead(dt, 3)
    a = dt[dt.shape[0] - 2]
    n4 = d4[d4.shape[0] - 4]
    trig = _fold(trig, n_lead, 4 * a, n_b).reshape(4, a, n_lead * n_b)
    t4 = _fold_ops(t4, n_lead, n4, 16, n_b).reshape(n4, 2, 4, 4, n_lead * n_b)
    return trig, t4, n_lead, n_b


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
def _firsts(trig, n_lead, n_b):
    """trig [4, A, L x B] -> [4, A, L]: each problem's first sample (a shared row is the
    same for all of a problem's samples)."""
    out = np.empty((4, trig.shape[1], n_lead), trig.dtype)
    for i in range(4):
        for r in range(trig.shape[1]):
            for ell in range(n_lead):
                out[i, r, ell] = trig[i, r, ell * n_b]
    return out


@_jit
def _u2_tables(members, gb, paulis, shared, trig, n_lead, n_b, like):
    """Every 2x2 op's matrices [N2, 2, 2, 2, N] (op, re/im, row, col); a shared op's built
    once per problem and copied to its samples. Also the split of the ops and the problems'
    trig [4, A, L]."""
    n2, n_s = members.shape[0], trig.shape[2]
    per, sh = _op_split(shared)
    t2 = np.empty((n2, 2, 2, 2, n_s), like.dtype)
    hk.build_u2(members, gb, paulis, trig, t2, per)
    trig_l = _firsts(trig, n_lead, n_b)
    h = np.empty((n2, 2, 2, 2, n_lead), like.dtype)
    hk.build_u2(members, gb, paulis, trig_l, h, sh)
    for t in sh:
        for ri in range(2):
            for r in range(2):
                for c in range(2):
                    for ell in range(n_lead):
                        v = h[t, ri, r, c, ell]
                        for b in range(ell * n_b, (ell + 1) * n_b):
                            t2[t, ri, r, c, b] = v
    return t2, per, sh, trig_l


@_jit
def _angle_grads(members, ga, gb, paulis, trig, trig_l, per, sh, g2, n_lead, n_b):
    """d/d(angle rows) [A, N]: per-sample ops per sample; a shared op's cotangent summed
    over each problem's samples first, its gradient put on the problem's first sample
    (the caller sums the samples)."""
    n2, n_s = members.shape[0], trig.shape[2]
    dtheta = np.zeros((trig.shape[1], n_s), g2.dtype)
    hk.grad_u2(members, ga, gb, paulis, trig, g2, dtheta, per)
    h = np.zeros((n2, 2, 2, 2, n_lead), g2.dtype)
    for t in sh:
        for ri in range(2):
            for r in range(2):
                for c in range(2):
                    for ell in range(n_lead):
                        acc = 0.0
                        for b in range(ell * n_b, (ell + 1) * n_b):
                            acc += g2[t, ri, r, c, b]
                        h[t, ri, r, c, ell] = acc
    dth_l = np.zeros((trig.shape[1], n_lead), g2.dtype)
    hk.grad_u2(members, ga, gb, paulis, trig_l, h, dth_l, sh)
    for r in range(dth_l.shape[0]):
        for ell in range(n_lead):
            dtheta[r, ell * n_b] += dth_l[r, ell]
    return dtheta


@_jit
def forward_frame(frame, like):
    """The forward target's body (see the module docstring)."""
    n, program, perms, inverses, members, paulis, shared, signs, ga, gb = _plan(frame, like)
    trig, t4, n_lead, n_b = _inputs(frame, like)
    d, n_r, n_s = 1 << n, signs.shape[1], n_lead * n_b
    t2, _, _, _ = _u2_tables(members, gb, paulis, shared, trig, n_lead, n_b, like)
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
    n, program, perms, inverses, members, paulis, shared, signs, ga, gb = _plan(frame, like)
    trig, t4, n_lead, n_b = _inputs(frame, like)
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
    t2, per, sh, trig_l = _u2_tables(members, gb, paulis, shared, trig, n_lead, n_b, like)
    g2 = np.zeros_like(t2)
    g4 = np.zeros_like(t4)
    hk.backward(program, n, perms, inverses, t2, t4, signs, psi, ct, g2, g4)
    dtheta = _angle_grads(members, ga, gb, paulis, trig, trig_l, per, sh, g2, n_lead, n_b)
    out0, _ = _buffer(frame, True, 0, like)
    _unfold(dtheta, n_lead, trig.shape[1], n_b, out0)
    out1, _ = _buffer(frame, True, 1, like)
    _unfold_ops(g4.reshape(g4.shape[0], 2, 16, n_s), n_lead, g4.shape[0], 16, n_b, out1)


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
