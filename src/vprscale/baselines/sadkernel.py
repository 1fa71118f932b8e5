"""Exact sums of absolute differences (SAD) between uint8 rows: a compiled, blocked kernel.

:func:`sad_matrix` gives ``SAD[q, r] = sum_k |query[q, k] - reference[r, k]|`` as integers for
every pair of rows; OpenSeqSLAM's difference matrix
(:func:`vprscale.baselines.openseqslam.difference_matrix_exact`) is this matrix divided by the
number of references.

How it is computed (numba, ``parallel=True``, cached next to this file):

- The rows are zero-padded to a multiple of :data:`WIDTH` bytes (a pad column contributes
  ``|0 - 0| = 0``), so the inner loop has no scalar tail.
- The micro-kernel (:func:`_make_sad_1xn`) is written in LLVM IR: one query row against
  :data:`N_REF` reference rows, one ``<32 x i8>`` load of the query per step reused for every
  reference, each term ``abs(zext(q) - zext(r))`` added to a ``<32 x i32>`` accumulator, and the
  accumulators reduced after the loop. This is the form that LLVM's x86 back end
  (``X86PartialReduction``) turns into packed byte SADs: ``vpsadbw`` on 32 bytes (AVX2, also
  used on AVX-512 machines) or two ``psadbw`` on 16 (SSE2); other targets get their own
  absolute-difference instructions. numba's own loops do not reach that form: its integer
  arithmetic is 64-bit, which the vectoriser keeps (8 bytes per step, no ``psadbw``).
- Blocking: the ``(Q, R)`` matrix is cut into tiles of :data:`TILE_QUERIES` x
  :data:`TILE_REFERENCES` pairs, shared by the threads (``prange``); inside a tile, a group of
  :data:`N_REF` references (8 KiB at 2048 pixels: L1) meets every query of the tile (128 KiB:
  L2) before the next group.
- Integers: the vector lanes hold 32-bit sums, exact below ``2**31``; rows longer than
  :data:`SPAN` pixels (``255 * SPAN < 2**31``) are summed span by span into an int64 result.

The compiled code targets the host CPU (numba's default; ``NUMBA_CPU_NAME`` and
``NUMBA_CPU_FEATURES`` override it, and numba's cache keeps one entry per CPU). Where the cache
directory next to this file is not writable numba uses its user-wide one; where neither is,
the kernel is compiled uncached in every process.
"""

from __future__ import annotations

import threading

import numba
import numpy as np
from numba import prange

WIDTH = 32  # bytes per vector step of the micro-kernel
N_REF = 4  # reference rows per micro-kernel call (register block; _sad_tiles stores 4)
TILE_QUERIES = 64  # query rows per tile: 128 KiB of 2048-pixel rows, kept in L2
TILE_REFERENCES = 128  # reference rows per tile
SPAN = 1 << 23  # pixels per exact 32-bit partial sum: 255 * 2**23 < 2**31
_INT32_MAX_PIXELS = np.iinfo(np.int32).max // 255  # SADs of longer rows may overflow int32
_WORK_PER_THREAD = 1 << 24  # abs-diffs (about a millisecond) below which another thread only waits

_LAUNCH_LOCK = threading.Lock()


def _make_sad_1xn(n_ref: int, width: int = WIDTH):
    """A numba intrinsic ``sad(q, i, r, j, k0, m) -> UniTuple(int32, n_ref)``.

    ``sum_{k0 <= k < k0 + m} |q[i, k] - r[j + t, k]|`` for ``t = 0 .. n_ref - 1``, on 2-D uint8
    arrays whose rows are contiguous; ``m`` must be a multiple of ``width`` and the sums below
    ``2**31``. Nothing is checked here: the callers in this module guarantee it.
    """
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    i1, i8, i32, i64 = ir.IntType(1), ir.IntType(8), ir.IntType(32), ir.IntType(64)
    bytes_t, lanes_t = ir.VectorType(i8, width), ir.VectorType(i32, width)

    @intrinsic
    def sad_1xn(typingctx, q, i, r, j, k0, m):
        sig = types.UniTuple(types.int32, n_ref)(q, i, r, j, k0, m)

        def codegen(context, builder, signature, args):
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
            abs_fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(lanes_t, [lanes_t, i1]), f"llvm.abs.v{width}i32"
            )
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
                return builder.zext(builder.load(ptr, align=1), lanes_t)

            qv = load(q_row)
            sums = []
            for acc, r_row in zip(accs, r_rows, strict=True):
                diff = builder.sub(qv, load(r_row), flags=["nsw"])
                sums.append(builder.add(acc, builder.call(abs_fn, [diff, ir.Constant(i1, 0)])))
            k_next = builder.add(k, ir.Constant(i64, width), flags=["nuw", "nsw"])
            k.add_incoming(k_next, loop)
            for acc, s in zip(accs, sums, strict=True):
                acc.add_incoming(s, loop)
            builder.cbranch(builder.icmp_signed("<", k_next, m), loop, done)

            builder.position_at_end(done)
            finals = []
            for s in sums:
                final = builder.phi(lanes_t)
                final.add_incoming(zero, entry)
                final.add_incoming(s, loop)
                finals.append(final)
            out = []
            for v in finals:  # horizontal sum: the shuffle pyramid LLVM's reductions use
                half = width // 2
                while half >= 1:
                    lanes = [half + x if x < half else x for x in range(width)]
                    mask = ir.Constant(ir.VectorType(i32, width), lanes)
                    v = builder.add(v, builder.shuffle_vector(v, ir.Constant(lanes_t, None), mask))
                    half //= 2
                out.append(builder.extract_element(v, ir.Constant(i32, 0)))
            return context.make_tuple(builder, signature.return_type, out)

        return sig, codegen

    return sad_1xn


def jit_parallel(fn):
    """``numba.njit(parallel=True, cache=True, nogil=True)``; uncached where no cache directory
    can be written (numba raises then instead of falling back)."""
    try:
        return numba.njit(parallel=True, cache=True, nogil=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(parallel=True, cache=False, nogil=True)(fn)


_sad_1xn = _make_sad_1xn(N_REF)
_sad_1x1 = _make_sad_1xn(1)


@jit_parallel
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
    out = np.zeros((q.shape[0], r.shape[0]), dtype=dtype)
    _launch(pad_rows(q), pad_rows(r), out, threads)
    return out
