"""The host engine's loops as XLA FFI handlers: numba C callbacks that XLA:CPU calls in the
compiled program, with no Python (a `jax.pure_callback` cost 0.25-2 ms per call here).

A handler reads XLA's call frame (xla/ffi/api/c_api.h: the frame, its argument and result
lists, each buffer's data pointer and dims) as 64-bit words at the offsets of FFI API 0.1 to
0.3, answers XLA's metadata query (this handler is written for API 0.1, no traits), and runs
host_kernels on the buffers. It never reads a layout it does not know: every call first
checks the API version and every struct_size XLA hands it (`_fault`), and refuses through
the API's own error (FAILED_PRECONDITION, a one-line message saying to use --engine pairs);
where even that function is out of reach (an unknown API), it reads and writes nothing and
leaves the metadata at version 0.0, which XLA refuses at registration. Before the first
compile, `check_ffi` registers a probe that reports what XLA hands it and raises a
ConfigError naming the versions on a mismatch.

Operands come vmapped with every leading axis broadcast (`vmap_method="broadcast_all"`):
the handler runs the problems (the flattened leading axes) one after another, each on its
own samples, with its shared ops' matrices built once (host_kernels' long loops), and
writes each problem's results in place. A call of at least THREAD_WORK amplitudes x
samples x problems runs on up to the plan's thread count (ints[7], host.host_threads):
threads of its own, started with the C library's pthread_create (`_run`), each taking
every parts-th problem or, for fewer problems than threads, a share of every problem's
samples; after a samples-split backward the calling thread takes the angle gradients over
all samples, so every number is the one thread's, bit for bit (tests/test_host_engine.py).
The workers are cfuncs the handlers call by symbol name (`register_thread_symbols`, before
a handler is compiled or loaded); where the C library has no pthread_create, a stand-in
starts nothing and every part runs on the calling thread. The plan's static arrays travel
as operands, so one handler serves every circuit; one handler per real dtype (float32,
float64).

Forward target, args: ints [8 + 4 n_ops + P 2^n + 2 N2 K + N2 + 5 N4 K4 + N4] (n, n_ops,
P, N2, K, N4, K4, threads, program, perms, the 2x2 ops' members, Paulis and shared-op flags, the
4x4 ops' members, generator columns and shared-op flags), reals [R 2^n + 2 N2 K + 10 N4 K4]
(signs, 2x2 gate a, b, 4x4 generator values, gate a, b), trig_s [..., 4, As, B] (the
per-sample angle rows' cos/sin, see host_engine), trig_h [..., 4, Ah] (the shared rows');
results: readouts [..., B, R], psi [..., 2, 2^n, B]. Backward target, args: the same four,
psi, ct [..., B, R]; results: d/d(angle) of the per-sample rows [..., As, B] and of the
shared rows [..., Ah] (summed over the samples). Every op's matrix is built here from its
gates' trig, a shared op's once per problem.

The compiled handlers are cached by numba (public `cache=True`) in a folder of their own
whose name carries a hash of host_kernels.py (numba checks a cache against the function's
own file only, and the handlers embed host_kernels' loops): an edit of the kernels gets a
fresh folder, and nothing is ever deleted implicitly.
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numba as nb
import numpy as np
from llvmlite import ir
from numba import carray, types
from numba.core import cgutils
from numba.extending import intrinsic

from qrl.errors import ConfigError
from qrl.quantum.engines.host import host_kernels as hk

# Not cached on their own: they are compiled into the cached handlers, whose cache folder
# follows host_kernels.py (their own cache would follow host_ffi.py only).
_jit = nb.njit(nogil=True)

# The layout this decoder reads (c_api.h; sizes in bytes, pointers and size_t 8 bytes).
# XLA_FFI_CallFrame: struct_size, extension_start, api, ctx, stage, then XLA_FFI_Args
# (words 5-9: struct_size, extension_start, size, types, args), XLA_FFI_Rets (10-14),
# XLA_FFI_Attrs (15-20); XLA_FFI_Api: struct_size, extension_start, api_version
# (struct_size, extension_start, major, minor), internal_api, XLA_FFI_Error_Create (word 6).
_API_MAJOR, _API_MINOR_LO, _API_MINOR_HI = 0, 1, 3  # the API versions checked against
_FRAME_SIZE = 168  # XLA_FFI_CallFrame_STRUCT_SIZE (through attrs): at least this
_ARGS_SIZE = _RETS_SIZE = 40  # embedded in the frame: exactly this
_API_SIZE = 56  # XLA_FFI_Api through XLA_FFI_Error_Create: at least this
_VERSION_SIZE = 24  # XLA_FFI_Api_Version, embedded: exactly this
_ERROR_ARGS_SIZE = 32  # XLA_FFI_Error_Create_Args
_EXTENSION_SIZE = 24  # XLA_FFI_Extension_Base: at least this
_METADATA_EXTENSION_SIZE = 32  # XLA_FFI_Metadata_Extension: at least this
_METADATA_SIZE = 36  # XLA_FFI_Metadata (through traits): at least this
_BUFFER_SIZE = 48  # XLA_FFI_Buffer (through dims): at least this
_STAGE_EXECUTE, _TYPE_BUFFER, _EXT_METADATA = 3, 1, 1
_S32, _F32, _F64 = 4, 11, 12  # XLA_FFI_DataType
_FAILED_PRECONDITION = 9  # XLA_FFI_Error_Code

# What `check_ffi` compares the probe's report with (Python only: the compiled handlers
# hold their own copies of the constants above).
EXPECTED = {"frame": _FRAME_SIZE, "args": _ARGS_SIZE, "rets": _RETS_SIZE,
            "api": _API_SIZE, "major": _API_MAJOR,
            "minor": (_API_MINOR_LO, _API_MINOR_HI)}
_STRUCTS = {"frame": "XLA_FFI_CallFrame", "args": "XLA_FFI_Args", "rets": "XLA_FFI_Rets",
            "api": "XLA_FFI_Api"}
_AT_LEAST = ("frame", "api")  # structs read through a pointer: a longer one keeps its prefix

# Why a call is refused: 1-5 leave the API's error function out of reach (refused by
# reading and writing nothing), 6 on are reported through it.
_FAULTS = ("", "call frame struct_size", "api pointer", "XLA_FFI_Api struct_size",
           "XLA_FFI_Api_Version struct_size", "FFI API major version",
           "FFI API minor version", "XLA_FFI_Args struct_size", "XLA_FFI_Rets struct_size",
           "execution stage", "extension struct_size", "metadata extension struct_size",
           "XLA_FFI_Metadata struct_size", "metadata XLA_FFI_Api_Version struct_size",
           "argument count", "result count", "argument type", "result type",
           "XLA_FFI_Buffer struct_size", "buffer dtype")
_REPORTABLE = 6
_FAULT_NAMES = np.frombuffer("".join(_FAULTS).encode(), np.uint8)
_FAULT_START = np.cumsum([0] + [len(f) for f in _FAULTS]).astype(np.int64)
_SAY = [np.frombuffer(s.encode(), np.uint8) for s in (
    "qrl host engine: XLA handed a call frame this handler was not written for (",
    " is ", ", expected ", "; XLA FFI API ",
    "); use --engine pairs, or a jax whose XLA FFI API is 0.1 to 0.3")]
_SAY0, _SAY1, _SAY2, _SAY3, _SAY4 = _SAY
_PROBE = np.frombuffer(b"qrl-host-probe", np.uint8)
_PROBE_KEYS = [np.frombuffer(s.encode(), np.uint8) for s in (
    " frame=", " args=", " rets=", " api=", " major=", " minor=")]
_PK0, _PK1, _PK2, _PK3, _PK4, _PK5 = _PROBE_KEYS


@intrinsic
def _ptr(typingctx, addr):
    """An int64 address as a void pointer."""
    sig = types.voidptr(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return sig, codegen


@intrinsic
def _addr(typingctx, ptr):
    """A void pointer as an int64 address."""
    sig = types.int64(types.voidptr)

    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], ir.IntType(64))

    return sig, codegen


@intrinsic
def _call_c(typingctx, fn, arg):
    """Call the C function at address fn (void *f(void *)) with the address arg; its result
    as an address."""
    sig = types.int64(types.int64, types.int64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(cgutils.voidptr_t, [cgutils.voidptr_t])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        out = builder.call(f, [builder.inttoptr(args[1], cgutils.voidptr_t)])
        return builder.ptrtoint(out, ir.IntType(64))

    return sig, codegen


@_jit
def _words(addr, n):
    return carray(_ptr(addr), (n,), np.int64)


@_jit
def _api_version(api):
    """(major, minor) of XLA_FFI_Api's api_version (bytes 32 and 36)."""
    v = carray(_ptr(api + 32), (2,), np.int32)
    return v[0], v[1]


@_jit
def _api_fault(addr):
    """(fault, got, want) of the frame's header and API: 0 where both are known."""
    size = _words(addr, 1)[0]
    if size < _FRAME_SIZE:
        return 1, size, _FRAME_SIZE
    w = _words(addr, 21)
    api = w[2]
    if api == 0:
        return 2, 0, 1
    a = _words(api, 3)
    if a[0] < _API_SIZE:
        return 3, a[0], _API_SIZE
    if a[2] != _VERSION_SIZE:
        return 4, a[2], _VERSION_SIZE
    major, minor = _api_version(api)
    if major != _API_MAJOR:
        return 5, major, _API_MAJOR
    if minor < _API_MINOR_LO or minor > _API_MINOR_HI:
        return 6, minor, _API_MINOR_HI
    if w[5] != _ARGS_SIZE:
        return 7, w[5], _ARGS_SIZE
    if w[10] != _RETS_SIZE:
        return 8, w[10], _RETS_SIZE
    stage = carray(_ptr(addr + 32), (1,), np.int32)[0]
    if stage != _STAGE_EXECUTE:
        return 9, stage, _STAGE_EXECUTE
    return 0, 0, 0


@_jit
def _metadata_extension(addr):
    """(fault, got, want, address of XLA_FFI_Metadata or 0 if this is no metadata query)."""
    ext = _words(addr, 2)[1]
    for _ in range(64):  # a chain, not a cycle
        if ext == 0:
            break
        e = _words(ext, 1)
        if e[0] < _EXTENSION_SIZE:
            return 10, e[0], _EXTENSION_SIZE, 0
        e = _words(ext, 3)
        if (e[1] & 0xFFFFFFFF) == _EXT_METADATA:
            if e[0] < _METADATA_EXTENSION_SIZE:
                return 11, e[0], _METADATA_EXTENSION_SIZE, 0
            m = _words(_words(ext, 4)[3], 2)
            if m[0] < _METADATA_SIZE:
                return 12, m[0], _METADATA_SIZE, 0
            if m[1] != _VERSION_SIZE:
                return 13, m[1], _VERSION_SIZE, 0
            return 0, 0, 0, _words(ext, 4)[3]
        ext = e[2]
    return 0, 0, 0, 0


@_jit
def _operand_fault(lst, types_at, n, n_want, real, ints_first, count_fault):
    """(fault, got, want) of an argument or result list: count, types, buffers, dtypes."""
    if n != n_want:
        return count_fault, n, n_want
    kinds = carray(_ptr(types_at), (n,), np.int32)
    bufs = carray(_ptr(lst), (n,), np.int64)
    for i in range(n):
        if kinds[i] != _TYPE_BUFFER:
            return count_fault + 2, kinds[i], _TYPE_BUFFER
        b = _words(bufs[i], 1)
        if b[0] < _BUFFER_SIZE:
            return 18, b[0], _BUFFER_SIZE
        dtype = carray(_ptr(bufs[i] + 16), (1,), np.int32)[0]
        want = _S32 if ints_first and i == 0 else real
        if dtype != want:
            return 19, dtype, want
    return 0, 0, 0


@_jit
def _fault(addr, n_args, real):
    """(fault, got, want) of one call to a handler with n_args arguments (the int plan,
    then reals of XLA dtype `real`) and two real results: 0 where everything it reads is
    a layout it knows; a metadata query is checked down to the metadata it fills."""
    f, got, want = _api_fault(addr)
    if f:
        return f, got, want
    f, got, want, meta = _metadata_extension(addr)
    if f or meta:
        return f, got, want
    w = _words(addr, 21)
    f, got, want = _operand_fault(w[9], w[8], w[7], n_args, real, True, 14)
    if f:
        return f, got, want
    return _operand_fault(w[14], w[13], w[12], 2, real, False, 15)


@_jit
def _put(buf, pos, src):
    buf[pos:pos + src.shape[0]] = src
    return pos + src.shape[0]


@_jit
def _put_int(buf, pos, v):
    """Write v in decimal at buf[pos:]; the position after it."""
    if v < 0:
        buf[pos] = 45
        pos += 1
        v = -v
    digits = np.empty(20, np.uint8)
    n = 0
    while True:
        digits[n] = 48 + v % 10
        n += 1
        v //= 10
        if v == 0:
            break
    for i in range(n):
        buf[pos + i] = digits[n - 1 - i]
    return pos + n


@_jit
def _error(addr, buf, n):
    """XLA_FFI_Error_Create(FAILED_PRECONDITION, buf[:n]) through the frame's API (known
    to be reachable); the error's address."""
    buf[n] = 0
    api = _words(addr, 3)[2]
    args = np.zeros(4, np.int64)  # XLA_FFI_Error_Create_Args
    args[0] = _ERROR_ARGS_SIZE
    args[2] = buf.ctypes.data
    args[3] = _FAILED_PRECONDITION
    err = _call_c(_words(api, 7)[6], args.ctypes.data)
    if buf[0] + args[0] < 0:  # keeps both arrays alive through the call
        return 0
    return err


@_jit
def _refuse(addr, fault, got, want):
    """The error a handler returns for a fault: XLA's error saying what differs and what to
    do, or 0 (nothing read, nothing written) where the API's error function is out of
    reach."""
    if fault < _REPORTABLE:
        return 0
    buf = np.zeros(512, np.uint8)
    pos = _put(buf, 0, _SAY0)
    pos = _put(buf, pos, _FAULT_NAMES[_FAULT_START[fault]:_FAULT_START[fault + 1]])
    pos = _put_int(buf, _put(buf, pos, _SAY1), got)
    pos = _put_int(buf, _put(buf, pos, _SAY2), want)
    major, minor = _api_version(_words(addr, 3)[2])
    pos = _put_int(buf, _put(buf, pos, _SAY3), major)
    buf[pos] = 46
    pos = _put(buf, _put_int(buf, pos + 1, minor), _SAY4)
    return _error(addr, buf, pos)


@_jit
def _answer_metadata(addr) -> bool:
    """Fill XLA's metadata query (API version 0.1, no traits) if this call is one (the
    query already checked by _fault)."""
    meta = _metadata_extension(addr)[3]
    if meta == 0:
        return False
    m = carray(_ptr(meta), (9,), np.int32)
    m[6], m[7], m[8] = 0, 1, 0
    return True


@_jit
def _buffer(frame, results, i, like):
    """Buffer i of the call's arguments (or results): flat data (dtype of `like`) and dims."""
    w = _words(frame, 21)
    n = w[12] if results else w[7]
    lst = carray(_ptr(w[14] if results else w[9]), (n,), np.int64)
    b = _words(lst[i], 6)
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
def _plan(frame, like):
    """The static plan from the first two arguments (their first vmapped copy)."""
    ints, _ = _buffer(frame, False, 0, np.empty(0, np.int32))
    reals, _ = _buffer(frame, False, 1, like)
    n, n_ops, n_perm, n2, kmax, n4, k4 = (ints[0], ints[1], ints[2], ints[3], ints[4],
                                          ints[5], ints[6])
    d = 1 << n
    o = 8  # ints[7]: the threads a call may use (_parts)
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
    u2 = (members, paulis, per, sh, ga, gb, shared)
    u4 = (members4, per4, sh4, cols, vals, ga4, gb4, shared4)
    return n, program, perms, inverses, u2, u4, signs


@_jit
def _lead_count(frame, i):
    """How many vmapped copies argument i (a static vector) has."""
    _, dims = _buffer(frame, False, i, np.empty(0, np.int8))
    return _lead(dims, 1)


@_jit
def _inputs(frame, like):
    """The per-sample trig [L, 4, As, B] and the shared trig [L, 4, Ah] (L the vmapped
    problems, their leading axes flattened)."""
    trig, dt = _buffer(frame, False, 2, like)
    n_b = dt[dt.shape[0] - 1]
    n_lead = _lead(dt, 3)
    a_s = dt[dt.shape[0] - 2]
    th, dh = _buffer(frame, False, 3, like)
    a_h = dh[dh.shape[0] - 1]
    return trig.reshape(n_lead, 4, a_s, n_b), th.reshape(n_lead, 4, a_h), n_lead, n_b


@_jit
def _problem_trig(th, a_s):
    """One problem's trig for its shared ops [4, As + Ah, 1]: the shared rows from th
    [4, Ah], the per-sample rows left zero (the shared ops do not read them)."""
    out = np.zeros((4, a_s + th.shape[1], 1), th.dtype)
    for i in range(4):
        for r in range(th.shape[1]):
            out[i, a_s + r, 0] = th[i, r]
    return out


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
def _sample_sums(g, sh):
    """h[t, ..., 0] = the sum over the samples (one problem's) of g[t, ..., sample], for
    the shared ops t in sh."""
    h = np.zeros((g.shape[0], g.shape[1], 1), g.dtype)
    for t in sh:
        for i in range(g.shape[1]):
            acc = 0.0
            for b in range(g.shape[2]):
                acc += g[t, i, b]
            h[t, i, 0] = acc
    return h


@_jit
def _tables(u2, u4, trig, trig_l, like):
    """One problem's matrices: the per-sample ops' 2x2 [N2, 2, 2, 2, B] and 4x4
    [N4, 2, 4, 4, B] (op, re/im, row, col, sample) and the shared ops' one matrix each
    [N2, 2, 2, 2], [N4, 2, 4, 4] (from trig_l [4, A, 1]), with the shared flags: the
    kernels' `tables`."""
    members, paulis, per, sh, ga, gb, flags = u2
    members4, per4, sh4, cols, vals, ga4, gb4, flags4 = u4
    n2, n4, n_s = members.shape[0], members4.shape[0], trig.shape[2]
    t2 = np.empty((n2, 2, 2, 2, n_s), like.dtype)
    hk.build_u2(members, gb, paulis, trig, t2, per)
    h = np.empty((n2, 2, 2, 2, 1), like.dtype)
    hk.build_u2(members, gb, paulis, trig_l, h, sh)
    t4 = np.empty((n4, 2, 4, 4, n_s), like.dtype)
    hk.build_u4(members4, cols, vals, gb4, trig, t4, per4)
    h4 = np.empty((n4, 2, 4, 4, 1), like.dtype)
    hk.build_u4(members4, cols, vals, gb4, trig_l, h4, sh4)
    return (t2, t4, h.reshape(n2, 2, 2, 2), h4.reshape(n4, 2, 4, 4), flags, flags4)


@_jit
def _angle_grads(u2, u4, trig, trig_l, g2, g4):
    """One problem's d/d(angle rows): the per-sample rows [As, B] from the per-sample ops,
    the shared rows [A, 1] (rows below As zero) from the shared ops, whose cotangents are
    summed over the samples first."""
    members, paulis, per, sh, ga, gb, _ = u2
    members4, per4, sh4, cols, vals, ga4, gb4, _ = u4
    n2, n4, n_s = members.shape[0], members4.shape[0], trig.shape[2]
    dtheta = np.zeros((trig.shape[1], n_s), g2.dtype)
    hk.grad_u2(members, ga, gb, paulis, trig, g2, dtheta, per)
    hk.grad_u4(members4, cols, vals, ga4, gb4, trig, g4, dtheta, per4)
    dth_l = np.zeros((trig_l.shape[1], 1), g2.dtype)
    h = _sample_sums(g2.reshape(n2, 8, n_s), sh).reshape(n2, 2, 2, 2, 1)
    hk.grad_u2(members, ga, gb, paulis, trig_l, h, dth_l, sh)
    h4 = _sample_sums(g4.reshape(n4, 32, n_s), sh4).reshape(n4, 2, 4, 4, 1)
    hk.grad_u4(members4, cols, vals, ga4, gb4, trig_l, h4, dth_l, sh4)
    return dtheta, dth_l


@_jit
def _forward_samples(like, plan, trig, th, psi_all, r, ell, lo, hi):
    """Problem ell's forward on its samples lo:hi, its readouts into r [L, B, R] and its
    final states into psi_all [L, 2, 2^n, B] (a sample's numbers do not depend on which
    others run with it)."""
    n, program, perms, inverses, u2, u4, signs = plan
    out = np.empty((signs.shape[1], hi - lo), like.dtype)
    psi = np.empty((2, 1 << n, hi - lo), like.dtype)
    tables = _tables(u2, u4, np.ascontiguousarray(trig[ell][:, :, lo:hi]),
                     _problem_trig(th[ell], trig.shape[2]), like)
    hk.forward(program, n, perms, inverses, tables, signs, psi, out)
    psi_all[ell][:, :, lo:hi] = psi
    for b in range(hi - lo):
        for k in range(out.shape[0]):
            r[ell, lo + b, k] = out[k, b]


@_jit
def _forward_part(frame, like, part, parts):
    """Part `part` of `parts` of the forward target's body (see the module docstring): with
    at least as many problems as parts, every parts-th problem whole; else every problem's
    part-th share of the samples. Each part writes only its own problems' or samples'
    results."""
    plan = _plan(frame, like)
    trig, th, n_lead, n_b = _inputs(frame, like)
    d, n_r = 1 << plan[0], plan[6].shape[1]
    readouts, _ = _buffer(frame, True, 0, like)
    r = readouts.reshape(n_lead, n_b, n_r)
    psi_out, _ = _buffer(frame, True, 1, like)
    psi_all = psi_out.reshape(n_lead, 2, d, n_b)
    if n_lead >= parts:
        for ell in range(part, n_lead, parts):
            _forward_samples(like, plan, trig, th, psi_all, r, ell, 0, n_b)
        return
    lo, hi = part * n_b // parts, (part + 1) * n_b // parts
    if hi > lo:
        for ell in range(n_lead):
            _forward_samples(like, plan, trig, th, psi_all, r, ell, lo, hi)


@_jit
def _backward_samples(like, plan, trig, th, psi_all, c, ell, lo, hi):
    """Problem ell's adjoint sweep on its samples lo:hi (states psi_all [L, 2, 2^n, B],
    readout cotangents c [L, B, R]): the cotangents of its ops' matrices per sample
    ([N2, 2, 2, 2, hi - lo], [N4, 2, 4, 4, hi - lo])."""
    n, program, perms, inverses, u2, u4, signs = plan
    ct = np.empty((signs.shape[1], hi - lo), like.dtype)
    for b in range(hi - lo):
        for k in range(ct.shape[0]):
            ct[k, b] = c[ell, lo + b, k]
    tables = _tables(u2, u4, np.ascontiguousarray(trig[ell][:, :, lo:hi]),
                     _problem_trig(th[ell], trig.shape[2]), like)
    g2 = np.zeros_like(tables[0])
    g4 = np.zeros_like(tables[1])
    psi = np.ascontiguousarray(psi_all[ell][:, :, lo:hi])
    hk.backward(program, n, perms, inverses, tables, signs, psi, ct, g2, g4)
    return g2, g4


@_jit
def _put_angle_grads(plan, trig, th, ds, dh, ell, g2, g4):
    """Problem ell's angle gradients from its matrices' cotangents over all its samples:
    the per-sample rows' into ds [L, As, B], the shared rows' into dh [L, Ah]."""
    a_s = trig.shape[2]
    dtheta, dth_l = _angle_grads(plan[4], plan[5], trig[ell], _problem_trig(th[ell], a_s),
                                 g2, g4)
    ds[ell] = dtheta
    for r in range(dh.shape[1]):
        dh[ell, r] = dth_l[a_s + r, 0]


@_jit
def _backward_results(frame, like):
    """The backward target's results as [L, As, B] and [L, Ah]."""
    trig, th, n_lead, n_b = _inputs(frame, like)
    out0, _ = _buffer(frame, True, 0, like)
    out1, _ = _buffer(frame, True, 1, like)
    return (out0.reshape(n_lead, trig.shape[2], n_b), out1.reshape(n_lead, th.shape[2]))


@_jit
def _backward_part(frame, like, part, parts, g2_at, g4_at):
    """Part `part` of `parts` of the backward target's body, split as _forward_part. With
    problems split, a part does its problems whole; with samples split, it writes its
    samples' cotangents into the matrices' cotangents of every problem (g2_at, g4_at:
    [L, N2, 2, 2, 2, B], [L, N4, 2, 4, 4, B]), whose angle gradients the calling thread
    then takes over all samples at once (_angle_grads_all): the same sums, in the same
    order, as one thread."""
    plan = _plan(frame, like)
    trig, th, n_lead, n_b = _inputs(frame, like)
    d, n_r = 1 << plan[0], plan[6].shape[1]
    psi_in, _ = _buffer(frame, False, 4, like)
    psi_all = psi_in.reshape(n_lead, 2, d, n_b)
    ct_in, _ = _buffer(frame, False, 5, like)
    c = ct_in.reshape(n_lead, n_b, n_r)
    if n_lead >= parts:
        ds, dh = _backward_results(frame, like)
        for ell in range(part, n_lead, parts):
            g2, g4 = _backward_samples(like, plan, trig, th, psi_all, c, ell, 0, n_b)
            _put_angle_grads(plan, trig, th, ds, dh, ell, g2, g4)
        return
    lo, hi = part * n_b // parts, (part + 1) * n_b // parts
    if hi <= lo:
        return
    g2_all = carray(_ptr(g2_at), (n_lead, plan[4][0].shape[0], 2, 2, 2, n_b), like.dtype)
    g4_all = carray(_ptr(g4_at), (n_lead, plan[5][0].shape[0], 2, 4, 4, n_b), like.dtype)
    for ell in range(n_lead):
        g2, g4 = _backward_samples(like, plan, trig, th, psi_all, c, ell, lo, hi)
        g2_all[ell][:, :, :, :, lo:hi] = g2
        g4_all[ell][:, :, :, :, lo:hi] = g4


@_jit
def _angle_grads_all(frame, like, g2_all, g4_all):
    """After a samples-split backward: every problem's angle gradients from its matrices'
    cotangents over all samples, into the results (as _backward_part does per problem)."""
    plan = _plan(frame, like)
    trig, th, n_lead, _ = _inputs(frame, like)
    ds, dh = _backward_results(frame, like)
    for ell in range(n_lead):
        _put_angle_grads(plan, trig, th, ds, dh, ell, g2_all[ell], g4_all[ell])


# A call is split over threads only from this many amplitudes x samples x problems on
# (benchmarks/README.md, "host": below it a thread's start costs more than it saves).
THREAD_WORK = 1 << 14


@_jit
def _parts(frame, like):
    """How many threads this call runs on: the plan's thread count (ints[7]) where the
    call's work is at least THREAD_WORK, capped by its problems (or, for one problem, its
    samples); else 1."""
    ints, _ = _buffer(frame, False, 0, np.empty(0, np.int32))
    trig, th, n_lead, n_b = _inputs(frame, like)
    threads = ints[7]
    if threads < 2 or (1 << ints[0]) * n_b * n_lead < THREAD_WORK:
        return 1
    return min(threads, n_lead if n_lead >= 2 else n_b)


@_jit
def _part(w, like):
    """Run what a block w = (frame, kind, part, parts, g2 at, g4 at) names: part `part` of
    the forward (kind 0) or backward (1), or (2) the angle gradients after a samples-split
    backward. Only the workers call it: the handlers reach it through the worker symbol,
    so its code is compiled once per dtype."""
    if w[1] == 0:
        _forward_part(w[0], like, w[2], w[3])
    elif w[1] == 1:
        _backward_part(w[0], like, w[2], w[3], w[4], w[5])
    else:
        _, _, n_lead, n_b = _inputs(w[0], like)
        ints, _ = _buffer(w[0], False, 0, np.empty(0, np.int32))
        _angle_grads_all(w[0], like,
                         carray(_ptr(w[4]), (n_lead, ints[3], 2, 2, 2, n_b), like.dtype),
                         carray(_ptr(w[5]), (n_lead, ints[5], 2, 4, 4, n_b), like.dtype))


def _worker_name(like) -> str:
    return "qrl_host_worker_" + ("f32" if like.dtype == types.float32 else "f64")


@intrinsic
def _call_worker(typingctx, block_at, like):
    """This dtype's worker on the block at block_at, on the calling thread."""
    name = _worker_name(like)
    sig = types.void(types.int64, like)

    def codegen(context, builder, signature, args):
        vp = cgutils.voidptr_t
        worker = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vp, [vp]),
                                                name)
        builder.call(worker, [builder.inttoptr(args[0], vp)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _spawn(typingctx, tid_at, block_at, like):
    """pthread_create(tid_at, NULL, this dtype's worker, block_at): 0 if the thread
    started. The worker and pthread_create are symbols `register_thread_symbols` adds to
    the process (resolved when numba links or loads the handler)."""
    name = _worker_name(like)
    sig = types.int32(types.int64, types.int64, like)

    def codegen(context, builder, signature, args):
        vp = cgutils.voidptr_t
        worker = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vp, [vp]),
                                                name)
        create = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.IntType(32), [vp, vp, vp, vp]),
            "qrl_pthread_create")
        return builder.call(create, [builder.inttoptr(args[0], vp), ir.Constant(vp, None),
                                     builder.bitcast(worker, vp),
                                     builder.inttoptr(args[1], vp)])

    return sig, codegen


@intrinsic
def _join(typingctx, tid):
    """pthread_join(tid, NULL)."""
    sig = types.int32(types.int64)

    def codegen(context, builder, signature, args):
        vp = cgutils.voidptr_t
        join = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.IntType(32), [ir.IntType(64), vp]),
            "qrl_pthread_join")
        return builder.call(join, [args[0], ir.Constant(vp, None)])

    return sig, codegen


@_jit
def _run(frame, like, kind):
    """One call of a target (kind 0 forward, 1 backward) on _parts threads: parts 1, 2, ...
    on threads of their own, part 0 here, then the joins (a thread that did not start
    runs its part here instead); after a samples-split backward, the angle gradients."""
    parts = _parts(frame, like)
    block = np.zeros((parts + 1, 6), np.int64)
    for p in range(parts):
        block[p, 0], block[p, 1], block[p, 2], block[p, 3] = frame, kind, p, parts
    if parts == 1:
        _call_worker(block.ctypes.data, like)
        return block[0, 0]
    ints, _ = _buffer(frame, False, 0, np.empty(0, np.int32))
    _, _, n_lead, n_b = _inputs(frame, like)
    split = kind == 1 and n_lead < parts  # a samples-split backward
    g2_all = np.zeros((n_lead if split else 0, ints[3], 2, 2, 2, n_b), like.dtype)
    g4_all = np.zeros((n_lead if split else 0, ints[5], 2, 4, 4, n_b), like.dtype)
    for p in range(parts + 1):
        block[p, 4], block[p, 5] = g2_all.ctypes.data, g4_all.ctypes.data
    block[parts, 0], block[parts, 1] = frame, 2
    tids = np.zeros(parts, np.int64)
    started = np.zeros(parts, np.bool_)
    for p in range(1, parts):
        started[p] = _spawn(tids.ctypes.data + 8 * p, block.ctypes.data + 48 * p, like) == 0
    _call_worker(block.ctypes.data, like)
    for p in range(1, parts):
        if started[p]:
            _join(tids[p])
        else:
            _call_worker(block.ctypes.data + 48 * p, like)
    if split:
        _call_worker(block.ctypes.data + 48 * parts, like)
    return tids[0] + block[0, 0] + g2_all.size + g4_all.size  # all alive through the joins


def worker_f32(arg):
    """A thread's entry (pthread's void *(*)(void *)): the part its block names."""
    _part(_words(_addr(arg), 6), np.empty(0, np.float32))
    return _ptr(0)


def worker_f64(arg):
    _part(_words(_addr(arg), 6), np.empty(0, np.float64))
    return _ptr(0)


_SIG = types.voidptr(types.voidptr)
# One entry point per (target, dtype), spelled out: the dtype must be a compile-time
# constant of the body, and numba caches only module-level functions.


def forward_f32(frame):
    addr = _addr(frame)
    fault, got, want = _fault(addr, 4, _F32)
    if fault:
        return _ptr(_refuse(addr, fault, got, want))
    if not _answer_metadata(addr):
        _run(addr, np.empty(0, np.float32), 0)
    return _ptr(0)


def forward_f64(frame):
    addr = _addr(frame)
    fault, got, want = _fault(addr, 4, _F64)
    if fault:
        return _ptr(_refuse(addr, fault, got, want))
    if not _answer_metadata(addr):
        _run(addr, np.empty(0, np.float64), 0)
    return _ptr(0)


def backward_f32(frame):
    addr = _addr(frame)
    fault, got, want = _fault(addr, 6, _F32)
    if fault:
        return _ptr(_refuse(addr, fault, got, want))
    if not _answer_metadata(addr):
        _run(addr, np.empty(0, np.float32), 1)
    return _ptr(0)


def backward_f64(frame):
    addr = _addr(frame)
    fault, got, want = _fault(addr, 6, _F64)
    if fault:
        return _ptr(_refuse(addr, fault, got, want))
    if not _answer_metadata(addr):
        _run(addr, np.empty(0, np.float64), 1)
    return _ptr(0)


@_jit
def _probe_report(addr):
    """The probe's error, saying what XLA hands it (the frame's, XLA_FFI_Args' and
    XLA_FFI_Rets' struct_size, XLA_FFI_Api's and its version; -1 where the frame is too
    short to hold them), or 0 where the API's error function is out of reach."""
    size = _words(addr, 1)[0]
    if size < 24:
        return 0
    api = _words(addr, 3)[2]
    if api == 0:
        return 0
    a = _words(api, 3)
    if a[0] < _API_SIZE or a[2] != _VERSION_SIZE:
        return 0
    major, minor = _api_version(api)
    if major != _API_MAJOR:
        return 0
    n_args = n_rets = -1
    if size >= _FRAME_SIZE:
        w = _words(addr, 21)
        n_args, n_rets = w[5], w[10]
    buf = np.zeros(256, np.uint8)
    pos = _put(buf, 0, _PROBE)
    pos = _put_int(buf, _put(buf, pos, _PK0), size)
    pos = _put_int(buf, _put(buf, pos, _PK1), n_args)
    pos = _put_int(buf, _put(buf, pos, _PK2), n_rets)
    pos = _put_int(buf, _put(buf, pos, _PK3), a[0])
    pos = _put_int(buf, _put(buf, pos, _PK4), major)
    pos = _put_int(buf, _put(buf, pos, _PK5), minor)
    return _error(addr, buf, pos)


def probe(frame):
    """Always refuses, saying what it was handed (see check_ffi)."""
    return _ptr(_probe_report(_addr(frame)))


_HANDLERS = {("forward", np.dtype(np.float32)): forward_f32,
             ("forward", np.dtype(np.float64)): forward_f64,
             ("backward", np.dtype(np.float32)): backward_f32,
             ("backward", np.dtype(np.float64)): backward_f64}
_COMPILED: dict = {}
_CHECKED: list[str] = []


def handler(kind: str, real) -> tuple[str, int]:
    """The target name and C address of one handler, compiled (or loaded from numba's
    cache) on first use, after `check_ffi` and after the symbols its threads need: the
    first compile of a dtype's pair takes minutes on a small CPU, later processes load it
    in seconds."""
    key = (kind, np.dtype(real))
    if key not in _COMPILED:
        check_ffi()
        register_thread_symbols(real)
        _COMPILED[key] = _compile(_HANDLERS[key])
    fn = _HANDLERS[key]
    return f"qrl_host_{fn.__name__}", _COMPILED[key].address


_WORKERS = {np.dtype(np.float32): worker_f32, np.dtype(np.float64): worker_f64}
_SYMBOLS: dict = {}  # name -> the compiled object its address belongs to (kept alive)


def _no_pthread_create(tid, attr, fn, arg):
    return 1  # "did not start": the calling thread runs the part itself


def _no_pthread_join(tid, ret):
    return 0


def register_thread_symbols(real) -> None:
    """Add to the process the symbols the handlers' threads call: qrl_pthread_create and
    qrl_pthread_join (the C library's, or stand-ins that start nothing where it has none:
    every part then runs on the calling thread) and this dtype's worker (a cfunc, cached
    like the handlers). Once per process and name, before a handler is compiled or loaded:
    its code refers to them by name."""
    import ctypes

    from llvmlite import binding

    if "qrl_pthread_create" not in _SYMBOLS:
        try:
            libc = ctypes.CDLL(None)
            found = {name: ctypes.cast(getattr(libc, name), ctypes.c_void_p).value
                     for name in ("pthread_create", "pthread_join")}
        except (AttributeError, OSError):
            found = {}
        stand_ins = {"pthread_create": (types.int32(types.voidptr, types.voidptr,
                                                    types.voidptr, types.voidptr),
                                        _no_pthread_create),
                     "pthread_join": (types.int32(types.int64, types.voidptr),
                                      _no_pthread_join)}
        for name, (sig, fn) in stand_ins.items():
            kept = None if found.get(name) else nb.cfunc(sig)(fn)  # compiled only if needed
            binding.add_symbol(f"qrl_{name}", found.get(name) or kept.address)
            _SYMBOLS[f"qrl_{name}"] = kept
    name = f"qrl_host_worker_{'f32' if np.dtype(real) == np.float32 else 'f64'}"
    if name not in _SYMBOLS:
        worker = _compile(_WORKERS[np.dtype(real)])
        binding.add_symbol(name, worker.address)
        _SYMBOLS[name] = worker


def check_ffi() -> str:
    """Refuse, with a ConfigError naming the versions and saying to use `--engine pairs`,
    a jax whose XLA FFI hands the handlers a layout they were not written for; the API
    version ("0.3") otherwise. Registers a probe that always refuses, saying what XLA
    handed it (XLA calls a handler at registration to ask for its metadata), and compares
    that with EXPECTED; checked once per process."""
    if _CHECKED:
        return _CHECKED[0]
    import jax

    jax.devices("cpu")  # registration runs at once only with the CPU backend up
    try:
        jax.ffi.register_ffi_target("qrl_host_probe", jax.ffi.pycapsule(
            _compile(probe).address), platform="cpu")
        said = ""
    except Exception as e:  # noqa: BLE001 (the probe's report is XLA's error)
        said = str(e)
    found = re.search(r"qrl-host-probe frame=(-?\d+) args=(-?\d+) rets=(-?\d+) "
                      r"api=(-?\d+) major=(-?\d+) minor=(-?\d+)", said)
    lo, hi = EXPECTED["minor"]
    todo = (f"use --engine pairs, or a jax whose XLA FFI API is {EXPECTED['major']}.{lo} "
            f"to {EXPECTED['major']}.{hi}")
    where = f"jax {jax.__version__}, whose headers say XLA FFI API {header_version()}"
    if found is None:
        raise ConfigError(f"host engine: this jax's XLA FFI API is not one its handlers "
                          f"know ({where}); {todo}")
    seen = dict(zip(("frame", "args", "rets", "api", "major", "minor"),
                    map(int, found.groups()), strict=True))
    wrong = _mismatches(seen)
    if wrong:
        raise ConfigError(f"host engine: XLA's FFI is not the layout its handlers read "
                          f"({'; '.join(wrong)}; {where}); {todo}")
    _CHECKED.append(f"{seen['major']}.{seen['minor']}")
    return _CHECKED[0]


def _mismatches(seen: dict[str, int]) -> list[str]:
    """What the probe saw that EXPECTED does not allow, in words."""
    major, (lo, hi) = EXPECTED["major"], EXPECTED["minor"]
    wrong = []
    if seen["major"] != major or not lo <= seen["minor"] <= hi:
        wrong.append(f"API version {seen['major']}.{seen['minor']}, expected {major}.{lo} "
                     f"to {major}.{hi}")
    for key, struct in _STRUCTS.items():
        got, want = seen[key], EXPECTED[key]
        if got < want if key in _AT_LEAST else got != want:
            least = "at least " if key in _AT_LEAST else ""
            wrong.append(f"{struct} struct_size {got}, expected {least}{want}")
    return wrong


def header_version() -> str:
    """XLA_FFI_API_MAJOR.MINOR of the c_api.h that jax ships ("unknown" without it)."""
    try:
        import jax

        text = (Path(jax.ffi.include_dir()) / "xla/ffi/api/c_api.h").read_text()
        major = re.search(r"#define XLA_FFI_API_MAJOR (\d+)", text)
        minor = re.search(r"#define XLA_FFI_API_MINOR (\d+)", text)
        return f"{major.group(1)}.{minor.group(1)}"
    except (OSError, AttributeError):
        return "unknown"


def _compile(fn):
    """fn as a cfunc, cached in cache_folder() (uncached where no folder is writable)."""
    folder = cache_folder()
    if folder is None:
        return nb.cfunc(_SIG)(fn)
    with _numba_cache_dir(folder):
        return nb.cfunc(_SIG, cache=True)(fn)


@contextmanager
def _numba_cache_dir(folder: Path) -> Iterator[None]:
    """numba.config.CACHE_DIR (NUMBA_CACHE_DIR) set to folder while a cached function is
    made: numba picks its cache's place then."""
    saved = nb.config.CACHE_DIR
    nb.config.CACHE_DIR = str(folder)
    try:
        yield
    finally:
        nb.config.CACHE_DIR = saved


def kernels_digest() -> str:
    """A hash of host_kernels.py, whose loops this module's cached handlers embed."""
    return hashlib.sha256(Path(hk.__file__).read_bytes()).hexdigest()[:16]


def cache_folder() -> Path | None:
    """Where the handlers are cached: host_ffi-<numba version>-<kernels' hash> in the
    user's NUMBA_CACHE_DIR if set, else in this package's __pycache__, else in the user's
    cache folder; None where none is writable (the handlers are then compiled per
    process)."""
    name = f"host_ffi-{nb.__version__}-{kernels_digest()}"
    user = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    roots = [Path(nb.config.CACHE_DIR)] if nb.config.CACHE_DIR else []
    for root in [*roots, Path(__file__).parent / "__pycache__", Path(user) / "qrl"]:
        folder = root / name
        try:
            folder.mkdir(parents=True, exist_ok=True)
            probe_file = folder / f".write-check-{os.getpid()}"
            probe_file.touch()
            probe_file.unlink()
            return folder
        except OSError:
            continue
    return None


def drop_stale_cache(folder: Path, digest: str) -> bool:
    """An explicit clean-up (qrl never calls it on its own): for a folder that holds
    host_ffi's numba entries of whatever kernels (as the in-tree __pycache__ of earlier
    qrl versions did), remove those entries unless its stamp says `digest`, and stamp it.
    Only regular files named host_ffi.*.nbi / .nbc directly inside folder go; links are
    neither followed nor removed. True if it removed them."""
    stamp = folder / "host_ffi.kernels-hash"
    try:
        if folder.is_symlink() or stamp.is_symlink() or not folder.is_dir():
            return False
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        for f in folder.iterdir():
            if (f.name.startswith("host_ffi.") and f.suffix in (".nbi", ".nbc")
                    and not f.is_symlink() and f.is_file()):
                f.unlink()
        stamp.write_text(digest)
        return True
    except OSError:  # a read-only folder: nothing to do
        return False
