"""Exact sums of absolute differences (SAD) between uint8 rows: a compiled, blocked kernel.

:func:`sad_matrix` gives ``SAD[q, r] = sum_k |query[q, k] - reference[r, k]|`` as integers for
every pair of rows; OpenSeqSLAM's difference matrix
(:func:`vprscale.baselines.openseqslam.difference_matrix_exact`) is this matrix divided by the
number of references.

How it is computed (numba, ``parallel=True``, cached next to this file):

- The rows are zero-padded to a multiple of :data:`WIDTH` bytes (a pad column contributes
  ``|0 - 0| = 0``), so the inner loop has no scalar tail.
- The micro-kernel (:func:`_make_sad_1xn`) is written in LLVM IR: one query row against
  :data:`N_REF` reference rows, one load of the query per step reused for every reference, and
  on x86 the packed byte SAD instruction called by name: ``vpsadbw`` on 64 bytes (AVX-512BW),
  on 32 (AVX2) or ``psadbw`` on 16 (SSE2, every x86-64), chosen from the features numba
  compiles for (:func:`instruction_set`). Its 64-bit lanes are summed after the loop. Other
  architectures get a generic vector form (``abs(zext(q) - zext(r))`` in 32-bit lanes) that
  their back ends map to their own absolute-difference instructions. numba's own loops reach
  neither: its integer arithmetic is 64-bit, which the vectoriser keeps (8 bytes per step).
- Trust: before its first use in a process, :func:`sad_matrix` runs the compiled kernel on a
  small case covering every code path and compares it with numpy; a compiler that gets it
  wrong raises ``RuntimeError`` instead of giving wrong numbers. (LLVM 22 did, for the generic
  form on AVX-512 machines; hence the named instructions.)
- Blocking: the ``(Q, R)`` matrix is cut into tiles of :data:`TILE_QUERIES` x
  :data:`TILE_REFERENCES` pairs, shared by the threads (``prange``); inside a tile, a group of
  :data:`N_REF` references (8 KiB at 2048 pixels: L1) meets every query of the tile (128 KiB:
  L2) before the next group.
- Integers: each span's sum is returned as 32 bits, exact below ``2**31``; rows longer than
  :data:`SPAN` pixels (``255 * SPAN < 2**31``) are summed span by span into an int64 result.

The compiled code targets the host CPU (numba's default; ``NUMBA_CPU_NAME`` and
``NUMBA_CPU_FEATURES`` override it, and numba's cache keeps one entry per CPU). Where the cache
directory next to this file is not writable numba uses its user-wide one; where neither is,
the kernel is compiled uncached in every process. ``VPRSCALE_SAD_ISA`` (``avx512bw``,
``avx2``, ``sse2`` or ``portable``) forces one form where the target has it, uncached, for
tests and benchmarks.
"""

from __future__ import annotations

import os
import platform
import threading

import numba
import numpy as np
from numba import prange

WIDTH = 64  # rows are padded to a multiple of this (every micro-kernel step: 16, 32 or 64)
N_REF = 4  # reference rows per micro-kernel call (register block; _sad_tiles stores 4)
TILE_QUERIES = 64  # query rows per tile: 128 KiB of 2048-pixel rows, kept in L2
TILE_REFERENCES = 128  # reference rows per tile
SPAN = 1 << 23  # pixels per exact 32-bit partial sum: 255 * 2**23 < 2**31
_INT32_MAX_PIXELS = np.iinfo(np.int32).max // 255  # SADs of longer rows may overflow int32
_WORK_PER_THREAD = 1 << 24  # abs-diffs (about a millisecond) below which another thread only waits

_LAUNCH_LOCK = threading.Lock()


ISA_ENV = "VPRSCALE_SAD_ISA"
ISAS = ("avx512bw", "avx2", "sse2", "portable")


def _forced_isa() -> str | None:
    """``VPRSCALE_SAD_ISA`` when set (one of :data:`ISAS`), else None."""
    value = os.environ.get(ISA_ENV, "").strip().lower()
    if not value:
        return None
    if value not in ISAS:
        raise ValueError(f"{ISA_ENV}={value!r}: expected one of {', '.join(ISAS)} (or unset)")
    return value


def target_features() -> str:
    """The instruction-set features numba compiles for (``NUMBA_CPU_FEATURES``, else the host
    CPU's, as numba's JIT target chooses them), in LLVM's ``+avx2,-avx512bw,...`` form."""
    from numba.core.codegen import get_host_cpu_features

    if numba.config.CPU_FEATURES is not None:
        return numba.config.CPU_FEATURES
    return get_host_cpu_features()


def instruction_set(features: str | None = None, machine: str | None = None) -> str:
    """The packed SAD the micro-kernel is built on for these target features: ``"avx512bw"``
    (64 bytes per ``vpsadbw`` on zmm), ``"avx2"`` (32 on ymm), ``"sse2"`` (16 on xmm: every
    x86-64), or ``"portable"`` (LLVM's generic vector IR, on other architectures); the form
    ``VPRSCALE_SAD_ISA`` names instead, when set and the target has it."""
    features = target_features() if features is None else features
    machine = (platform.machine() if machine is None else machine).lower()
    enabled = {f[1:] for f in features.split(",") if f.startswith("+")}
    available = ["portable"]
    if machine in ("x86_64", "amd64"):
        available[:0] = [isa for isa in ("avx512bw", "avx2") if isa in enabled] + ["sse2"]
    forced = _forced_isa()
    if forced is None:
        return available[0]
    if forced not in available:
        raise ValueError(
            f"{ISA_ENV}={forced!r}, but the compiled-for target ({machine}, features "
            f"{features or 'of its CPU name'}) offers only {', '.join(available)}"
        )
    return forced


# bytes per packed-SAD instruction, and LLVM's name for it
PSADBW = {
    "avx512bw": (64, "llvm.x86.avx512.psad.bw.512"),
    "avx2": (32, "llvm.x86.avx2.psad.bw"),
    "sse2": (16, "llvm.x86.sse2.psad.bw"),
}


def _make_sad_1xn(n_ref: int):
    """A numba intrinsic ``sad(q, i, r, j, k0, m) -> UniTuple(int32, n_ref)``.

    ``sum_{k0 <= k < k0 + m} |q[i, k] - r[j + t, k]|`` for ``t = 0 .. n_ref - 1``, on 2-D uint8
    arrays whose rows are contiguous; ``m`` must be a multiple of :data:`WIDTH` and the sums
    below ``2**31``. Nothing is checked here: the callers in this module guarantee it.

    On x86 each step loads ``width`` bytes of the query once, reuses them for every reference,
    and calls the packed SAD instruction itself (``llvm.x86.*.psad.bw``: ``width / 8`` exact
    64-bit sums of 8 absolute differences each), adding into 64-bit lanes; the lanes are summed
    after the loop. The instruction is named rather than left for LLVM to find: LLVM 22 (numba
    0.68) turns the generic form, ``abs(zext(q) - zext(r))`` summed in 32-bit lanes, into wrong
    integers when AVX-512 is enabled (measured on an AMD EPYC Zen 5, 2026-12-24: 3 of every 4
    references off by up to 5%). Other architectures get that generic form (their own
    absolute-difference instructions), and :func:`sad_matrix` checks the compiled kernel
    against numpy once per process before trusting it.
    """
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    i1, i8, i32, i64 = ir.IntType(1), ir.IntType(8), ir.IntType(32), ir.IntType(64)

    @intrinsic
    def sad_1xn(typingctx, q, i, r, j, k0, m):
        sig = types.UniTuple(types.int32, n_ref)(q, i, r, j, k0, m)

        def codegen(context, builder, signature, args):
            isa = instruction_set(getattr(context.codegen(), "_tm_features", None))
            if isa == "portable":
                width = 32
                bytes_t = ir.VectorType(i8, width)
                lanes_t = ir.VectorType(i32, width)
                abs_fn = cgutils.get_or_insert_function(
                    builder.module,
                    ir.FunctionType(lanes_t, [lanes_t, i1]),
                    f"llvm.abs.v{width}i32",
                )

                def step(qv, rv):
                    diff = builder.sub(
                        builder.zext(qv, lanes_t), builder.zext(rv, lanes_t), flags=["nsw"]
                    )
                    return builder.call(abs_fn, [diff, ir.Constant(i1, 0)])

            else:
                width, name = PSADBW[isa]
                bytes_t = ir.VectorType(i8, width)
                lanes_t = ir.VectorType(i64, width // 8)
                psad = cgutils.get_or_insert_function(
                    builder.module, ir.FunctionType(lanes_t, [bytes_t, bytes_t]), name
                )

                def step(qv, rv):
                    return builder.call(psad, [qv, rv])

            n_lanes = lanes_t.count
            qa = context.make_array(signature.args[0])(context, builder, args[0])
            ra = context.make_array(signature.args[2])(context, builder, args[2])
            qi, rj, k0, m = (
                context.cast(builder, args[x], signature.args[x], types.int64) for x in (1, 3, 4, 5)
            )
            q_stride = cgutils.unpack_tuple(builder, qa.strides, 2)[0]
            r_stride = cgutils.unpack_tuple(builder, ra.strides, 2)[0]
            q_data = builder.bitcast(qa.data, i8.as_pointer())
            r_data = builder.bitcast(ra.data, i8.as_pointer())

            def row(data, index, stride):
                return builder.gep(data, [builder.add(builder.mul(index, stride), k0)])

            q_row = row(q_data, qi, q_stride)
            r_rows = [
                row(r_data, builder.add(rj, ir.Constant(i64, t)), r_stride) for t in range(n_ref)
            ]
            zero = ir.Constant(lanes_t, None)
            entry = builder.block
            loop = builder.append_basic_block("sad.loop")
            done = builder.append_basic_block("sad.done")
            builder.cbranch(builder.icmp_signed(">", m, ir.Constant(i64, 0)), loop, done)

            builder.position_at_end(loop)
            k = builder.phi(i64)
            k.add_incoming(ir.Constant(i64, 0), entry)
            accs = []
            for _ in range(n_ref):
                acc = builder.phi(lanes_t)
                acc.add_incoming(zero, entry)
                accs.append(acc)

            def load(base):
                ptr = builder.bitcast(builder.gep(base, [k]), bytes_t.as_pointer())
                return builder.load(ptr, align=1)

            qv = load(q_row)
            sums = [
                builder.add(acc, step(qv, load(r_row)))
                for acc, r_row in zip(accs, r_rows, strict=True)
            ]
            k_next = builder.add(k, ir.Constant(i64, width), flags=["nuw", "nsw"])
            k.add_incoming(k_next, loop)
            for acc, s in zip(accs, sums, strict=True):
                acc.add_incoming(s, loop)
            builder.cbranch(builder.icmp_signed("<", k_next, m), loop, done)

            builder.position_at_end(done)
            finals = []
            for s in sums:  # every phi first: they open the block
                final = builder.phi(lanes_t)
                final.add_incoming(zero, entry)
                final.add_incoming(s, loop)
                finals.append(final)
            out = []
            for v in finals:
                half = n_lanes // 2
                while half >= 1:  # horizontal sum: a shuffle pyramid
                    mask = [half + x if x < half else x for x in range(n_lanes)]
                    v = builder.add(
                        v,
                        builder.shuffle_vector(
                            v,
                            ir.Constant(lanes_t, None),
                            ir.Constant(ir.VectorType(i32, n_lanes), mask),
                        ),
                    )
                    half //= 2
                total = builder.extract_element(v, ir.Constant(i32, 0))
                out.append(builder.trunc(total, i32) if total.type != i32 else total)
            return context.make_tuple(builder, signature.return_type, out)

        return sig, codegen

    return sad_1xn


def jit_parallel(fn, cache: bool = True):
    """``numba.njit(parallel=True, cache=cache, nogil=True)``; uncached where no cache
    directory can be written (numba raises then instead of falling back)."""
    try:
        return numba.njit(parallel=True, cache=cache, nogil=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(parallel=True, cache=False, nogil=True)(fn)


_sad_1xn = _make_sad_1xn(N_REF)
_sad_1x1 = _make_sad_1xn(1)


def _sad_tiles(q, r, out, span):
    """``out[i, j] += SAD(q[i], r[j])`` (``out`` zeroed by the caller) for padded rows (a
    multiple of ``WIDTH`` bytes, summed in spans of ``span`` bytes, a multiple of ``WIDTH``),
    tile by tile in parallel."""
    n_q, m = q.shape
    n_r = r.shape[0]
    tiles_q = (n_q + TILE_QUERIES - 1) // TILE_QUERIES
    tiles_r = (n_r + TILE_REFERENCES - 1) // TILE_REFERENCES
    for t in prange(tiles_q * tiles_r):
        i0 = (t // tiles_r) * TILE_QUERIES
        i1 = min(n_q, i0 + TILE_QUERIES)
        j0 = (t % tiles_r) * TILE_REFERENCES
        j1 = min(n_r, j0 + TILE_REFERENCES)
        for k0 in range(0, m, span):
            w = min(span, m - k0)
            j = j0
            while j + N_REF <= j1:  # groups of N_REF (= 4) references, against every query
                for i in range(i0, i1):
                    s = _sad_1xn(q, i, r, j, k0, w)
                    out[i, j] += s[0]
                    out[i, j + 1] += s[1]
                    out[i, j + 2] += s[2]
                    out[i, j + 3] += s[3]
                j += N_REF
            while j < j1:  # the last R % 4 references of the tile
                for i in range(i0, i1):
                    out[i, j] += _sad_1x1(q, i, r, j, k0, w)[0]
                j += 1


_sad_tiles = jit_parallel(_sad_tiles, cache=_forced_isa() is None)  # a forced form: uncached


def pad_rows(x: np.ndarray) -> np.ndarray:
    """``(N, n)`` uint8 rows as a C-contiguous ``(N, m)`` array, ``m`` = ``n`` rounded up to a
    multiple of :data:`WIDTH`, zero-padded (``x`` itself when it already is one). Padded rows
    have the same SADs as the rows they pad."""
    x = np.asarray(x)
    if x.dtype != np.uint8 or x.ndim != 2:
        raise ValueError(f"expected (N, n) uint8 rows; got {x.dtype} of shape {x.shape}")
    n = x.shape[1]
    m = -(-n // WIDTH) * WIDTH
    if m == n and x.flags.c_contiguous:
        return x
    out = np.zeros((x.shape[0], m), dtype=np.uint8)
    out[:, :n] = x
    return out


def check_threads(threads) -> int:
    """``threads`` as an int, or ``ValueError`` unless it is an integer >= 1."""
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1; got {threads!r}")
    return int(threads)


def kernel_threads(threads: int, tiles: int, work: int, per_thread: int) -> int:
    """Threads for one launch: at most ``threads`` and ``NUMBA_NUM_THREADS``, one per tile and
    one per ``per_thread`` units of work (the results of vprscale's kernels do not depend on
    it)."""
    return max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS, tiles, work // per_thread))


def launch(kernel, n_threads: int, *args) -> None:
    """``kernel(*args)`` (a ``parallel=True`` numba function) in ``n_threads`` numba threads.

    numba's thread count belongs to the calling thread: it is set for this call and restored,
    so a caller in one thread of a bigger process changes nothing for the others. numba's
    ``workqueue`` layer (used where neither TBB nor OpenMP loads) must not be entered by two
    threads at once: those launches, and any before the layer is known, are serialised (one
    lock for every kernel of vprscale).
    """
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel launch yet in this process
        layer = None
    previous = numba.get_num_threads()
    numba.set_num_threads(n_threads)
    try:
        if layer in (None, "workqueue"):
            with _LAUNCH_LOCK:
                kernel(*args)
        else:
            kernel(*args)
    finally:
        numba.set_num_threads(previous)


def _launch(q: np.ndarray, r: np.ndarray, out: np.ndarray, threads: int) -> None:
    """Run the kernel in up to ``threads`` numba threads (:func:`kernel_threads`,
    :func:`launch`)."""
    n_q, m = q.shape
    n_r = r.shape[0]
    tiles = -(-n_q // TILE_QUERIES) * -(-n_r // TILE_REFERENCES)
    n_threads = kernel_threads(threads, tiles, n_q * n_r * m, _WORK_PER_THREAD)
    launch(_sad_tiles, n_threads, q, r, out, SPAN)


_CHECK_LOCK = threading.Lock()
_checked: set[str] = set()  # the result dtypes (compiled specialisations) checked so far


def check_kernel(dtype=np.int32) -> None:
    """Compare the kernel compiled for ``dtype`` results (int32, or int64 for long rows: each its
    own specialisation) with numpy on a small case covering all its paths (groups of 4
    references and the 1-reference tail, several tiles, padded tails, several spans), once per
    process and dtype; ``RuntimeError`` naming the compiled form and the compiler if any integer
    differs."""
    key = np.dtype(dtype).name
    if key in _checked:
        return
    with _CHECK_LOCK:
        if key in _checked:
            return
        rng = np.random.default_rng(20261224)
        n = 3 * WIDTH + 5
        q = rng.integers(0, 256, (TILE_QUERIES + 3, n), dtype=np.uint8)
        r = rng.integers(0, 256, (TILE_REFERENCES + 7, n), dtype=np.uint8)
        q[:, ::5], r[:, 1::7] = 255, 0  # the extremes
        r[-1] = q[0]
        want = np.abs(q[:, None, :].astype(np.int32) - r[None].astype(np.int32)).sum(-1)
        for span in (SPAN, WIDTH):  # one span per row; 64-byte spans summed
            got = np.zeros(want.shape, dtype=dtype)  # the specialisation sad_matrix will use
            launch(_sad_tiles, 1, pad_rows(q), pad_rows(r), got, span)
            if not np.array_equal(got, want):
                import llvmlite

                bad = int((got != want).sum())
                raise RuntimeError(
                    f"the compiled uint8 SAD kernel (form {instruction_set()!r}, CPU "
                    f"{numba.config.CPU_NAME or _host_cpu_name()}, numba {numba.__version__}, "
                    f"llvmlite {llvmlite.__version__}) gives wrong integers on this machine: "
                    f"{bad} of {got.size} sums differ from numpy's ({key} results). Force "
                    f"another form with {ISA_ENV}=sse2 (or avx2), or report it"
                )
        _checked.add(key)


def _host_cpu_name() -> str:
    import llvmlite.binding as ll

    return ll.get_host_cpu_name()


def sad_matrix(query_u8: np.ndarray, reference_u8: np.ndarray, threads: int = 1) -> np.ndarray:
    """Exact sums of absolute differences between every query row and every reference row.

    Args:
        query_u8: ``(Q, n)`` uint8.
        reference_u8: ``(R, n)`` uint8.
        threads: numba threads (at most ``NUMBA_NUM_THREADS``, by default the CPU count).

    Returns:
        ``(Q, R)`` ``SAD[q, r] = sum_k |query[q, k] - reference[r, k]|``: int32, or int64 when
        ``255 * n`` exceeds the int32 range.
    """
    check_threads(threads)
    q, r = np.asarray(query_u8), np.asarray(reference_u8)
    for name, x in (("query", q), ("reference", r)):
        if x.dtype != np.uint8 or x.ndim != 2:
            raise ValueError(f"{name} rows must be (N, n) uint8; got {x.dtype} of shape {x.shape}")
    if q.shape[1] != r.shape[1]:
        raise ValueError(f"query and reference rows differ in length: {q.shape[1]} vs {r.shape[1]}")
    n = q.shape[1]
    dtype = np.int32 if n <= _INT32_MAX_PIXELS else np.int64
    if n == 0 or q.shape[0] == 0 or r.shape[0] == 0:
        return np.zeros((q.shape[0], r.shape[0]), dtype=dtype)
    check_kernel(dtype)
    out = np.zeros((q.shape[0], r.shape[0]), dtype=dtype)
    _launch(pad_rows(q), pad_rows(r), out, threads)
    return out
