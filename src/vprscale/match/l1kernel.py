"""float32 L1 distances (sums of absolute differences) bit for bit as faiss computes them.

:func:`l1_distances` gives ``L1[q, r] = sum_k |query[q, k] - reference[r, k]|`` for every pair of
float32 rows, with the same float32 roundings as ``faiss.pairwise_distances(query, reference,
metric=faiss.METRIC_L1)`` of faiss-cpu 1.16.1 on an AVX2 machine, and several times faster.

What faiss computes (faiss-cpu 1.16.1, the PyPI wheel: one ``libfaiss.so`` built by GCC 14 with
dynamic dispatch, ``get_compile_options()`` = ``"OPTIMIZE DD AVX2"``): ``pairwise_distances``
calls ``pairwise_extra_distances`` (faiss/utils/extra_distances.cpp), an OpenMP loop over the
query rows that calls ``fvec_L1(x, y, d)`` once per pair (``VectorDistance<METRIC_L1>``), and
``fvec_L1`` dispatches on ``faiss.SIMDConfig.level`` (auto-detected, ``AVX2`` here) to
``fvec_L1<SIMDLevel::AVX2>``. That one (faiss/utils/simd_impl/distances_autovec-inl.h, compiled
in distances_avx2.cpp) is the plain loop ``res += fabs(x[i] - y[i])`` under
``FAISS_PRAGMA_IMPRECISE_LOOP``, so the order of its sums is the one GCC chose when it vectorised
the loop; read from the machine code of ``fvec_L1<(faiss::SIMDLevel)1>`` in the wheel's
``libfaiss.so``, and checked bit for bit against faiss (tests/test_l1kernel.py):

1. ``n8 = d // 8`` blocks of 8: one ``<8 x float>`` accumulator ``acc`` (one vector register;
   the unrolled loop keeps a single dependency chain), ``acc = acc + |x[8b:8b+8] - y[8b:8b+8]|``
   for ``b = 0 .. n8 - 1`` in order, from ``acc = 0``;
2. ``h = acc[0:4] + acc[4:8]`` (``<4 x float>``; zero when ``n8 = 0``);
3. if 4 or more of the ``d % 8`` tail elements remain: ``h = h + |x[k:k+4] - y[k:k+4]|``
   (``k = 8 * n8``) and ``k += 4``;
4. ``s = (h[0] + h[2]) + (h[1] + h[3])``;
5. the last ``d % 4`` elements (at most 3) one at a time: ``s = s + |x[k] - y[k]|``.

Other faiss builds and machines order the sums otherwise: on a CPU with AVX-512 faiss 1.16.1
dispatches to ``fvec_L1<SIMDLevel::AVX512>`` (16 lanes, reduced 16 -> 8 -> 4 -> 1, an 8-lane tail
step, then up to 7 single elements), and with ``FAISS_SIMD_LEVEL=NONE`` to the SSE2 baseline (4
lanes), so faiss's own L1 distances there differ in the last bits from the ones on this machine.
This module always computes the AVX2 order above (its ``<8 x float>`` arithmetic is the same on
any x86 CPU; LLVM only picks the registers), so it matches faiss on AVX2 machines (this one, CI),
and on an AVX-512 machine it matches what faiss gives on AVX2 machines, not what faiss gives
there (``FAISS_SIMD_LEVEL=AVX2`` makes faiss agree with it).

How it is computed (numba, ``parallel=True``, cached next to this file; no fastmath, so LLVM
keeps every float32 addition as written):

- The micro-kernel (:func:`_make_l1_acc`), written in LLVM IR, runs step 1 for a register block
  of :data:`MQ` queries x :data:`NR` references (8 ``<8 x float>`` accumulators), each query
  and reference block of 8 floats loaded once per step and reused by the pairs it meets. The
  accumulators start from and return to a scratch array, so the rows are summed a span of
  :data:`SPAN` floats at a time (the order of every accumulator's additions stays that of step
  1): a group of :data:`NR` reference spans (12 KiB) stays in L1 while the tile's queries
  pass, two at a time.
- Steps 2 to 5 for each pair in plain numba float32 scalars, as faiss orders them.
- Blocking: the ``(Q, R)`` matrix is cut into tiles of :data:`TILE_QUERIES` x
  :data:`TILE_REFERENCES` pairs, shared by the threads (``prange``).

faiss's top-K L1 search (``faiss.knn(..., metric=faiss.METRIC_L1)``, used by
:func:`vprscale.match.similarity.topk_faiss`) calls the same ``fvec_L1`` per pair, so its scores
are these distances too.

NaN inputs give NaN (faiss too), but not necessarily the same NaN bit pattern. Every pair is
computed by one thread in one order, so the results do not depend on the number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import prange

# the uint8 SAD kernel's compile and launch helpers (one launch lock for both kernels)
from vprscale.baselines.sadkernel import check_threads, jit_parallel, kernel_threads, launch

LANES = 8  # faiss's AVX2 accumulator: one <8 x float>
MQ = 2  # queries per micro-kernel call (register block)
NR = 4  # references per micro-kernel call
SPAN = 768  # floats of each row per micro-kernel call (a multiple of LANES): 3 KiB
TILE_QUERIES = 64  # query rows per tile: 192 KiB of spans, kept in L2
TILE_REFERENCES = 64  # reference rows per tile
MINUS_ONE = np.float32(-1.0)  # passed at run time: see _make_l1_acc
_WORK_PER_THREAD = 1 << 24  # abs-diffs (a few milliseconds) below which another thread only waits


def _make_l1_acc(mq: int, nr: int):
    """A numba intrinsic ``l1_acc(q, i, r, j, k0, nb, acc, a0, ld, minus_one)``.

    For ``t < mq``, ``u < nr``: ``acc[a0 + t * ld + u, :] += |q[i + t, c] - r[j + u, c]|`` for
    the blocks ``c = k0 + 8b .. k0 + 8b + 7``, ``b = 0 .. nb - 1`` in order, every lane of
    ``acc`` a float32 sum of its own (step 1 of the module docstring, resumed from ``acc``). ``q``
    and ``r`` are 2-D float32 arrays with contiguous rows, ``acc`` a C-contiguous ``(n, 8)``
    float32 array. Nothing is checked here: the callers in this module guarantee the bounds.
    """
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    i8, i64, f32 = ir.IntType(8), ir.IntType(64), ir.FloatType()
    vec_t = ir.VectorType(f32, LANES)

    @intrinsic
    def l1_acc(typingctx, q, i, r, j, k0, nb, acc, a0, ld, minus_one):
        sig = types.none(q, i, r, j, k0, nb, acc, a0, ld, minus_one)

        def codegen(context, builder, signature, args):
            qa = context.make_array(signature.args[0])(context, builder, args[0])
            ra = context.make_array(signature.args[2])(context, builder, args[2])
            aa = context.make_array(signature.args[6])(context, builder, args[6])
            qi, rj, k0, nb, a0, ld = (
                context.cast(builder, args[x], signature.args[x], types.int64)
                for x in (1, 3, 4, 5, 7, 8)
            )
            q_stride = cgutils.unpack_tuple(builder, qa.strides, 2)[0]
            r_stride = cgutils.unpack_tuple(builder, ra.strides, 2)[0]

            def row(data, index, stride, offset):
                """float* to element ``offset`` of row ``index``."""
                base = builder.bitcast(data, i8.as_pointer())
                ptr = builder.gep(base, [builder.mul(index, stride)])
                return builder.gep(builder.bitcast(ptr, f32.as_pointer()), [offset])

            q_rows = [
                row(qa.data, builder.add(qi, ir.Constant(i64, t)), q_stride, k0) for t in range(mq)
            ]
            r_rows = [
                row(ra.data, builder.add(rj, ir.Constant(i64, u)), r_stride, k0) for u in range(nr)
            ]
            acc_data = builder.bitcast(aa.data, f32.as_pointer())
            acc_ptrs = []
            for t in range(mq):
                for u in range(nr):
                    a = builder.add(
                        a0, builder.add(builder.mul(ir.Constant(i64, t), ld), ir.Constant(i64, u))
                    )
                    ptr = builder.gep(acc_data, [builder.mul(a, ir.Constant(i64, LANES))])
                    acc_ptrs.append(builder.bitcast(ptr, vec_t.as_pointer()))
            fabs = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(vec_t, [vec_t]), f"llvm.fabs.v{LANES}f32"
            )
            # q - r as fmuladd(r, minus_one, q): fused, one rounding of q + (-r); unfused, the
            # exact -r then that addition; either way the float32 q - r, bit for bit. It puts
            # the subtraction on the FMA (or multiply) pipes and leaves the adders to the sums
            # (up to 4/3 the rate where two FP adds per element bound the loop). minus_one is
            # the caller's run-time -1.0, so that LLVM cannot fold it back into a subtraction.
            fma = cgutils.get_or_insert_function(
                builder.module,
                ir.FunctionType(vec_t, [vec_t, vec_t, vec_t]),
                f"llvm.fmuladd.v{LANES}f32",
            )
            i32 = ir.IntType(32)
            m1 = context.cast(builder, args[9], signature.args[9], types.float32)
            m1 = builder.insert_element(ir.Constant(vec_t, None), m1, ir.Constant(i32, 0))
            zeros = ir.Constant(ir.VectorType(i32, LANES), [0] * LANES)
            m1 = builder.shuffle_vector(m1, ir.Constant(vec_t, None), zeros)
            start = [builder.load(p, align=4) for p in acc_ptrs]
            entry = builder.block
            loop = builder.append_basic_block("l1.loop")
            done = builder.append_basic_block("l1.done")
            builder.cbranch(builder.icmp_signed(">", nb, ir.Constant(i64, 0)), loop, done)

            builder.position_at_end(loop)
            b = builder.phi(i64)
            b.add_incoming(ir.Constant(i64, 0), entry)
            accs = []
            for s in start:
                phi = builder.phi(vec_t)
                phi.add_incoming(s, entry)
                accs.append(phi)
            offset = builder.mul(b, ir.Constant(i64, LANES), flags=["nuw", "nsw"])

            def load(row_ptr):
                ptr = builder.bitcast(builder.gep(row_ptr, [offset]), vec_t.as_pointer())
                return builder.load(ptr, align=4)

            qv = [load(p) for p in q_rows]
            sums = [None] * (mq * nr)
            for u in range(nr):
                rv = load(r_rows[u])
                for t in range(mq):
                    n = t * nr + u
                    diff = builder.call(fabs, [builder.call(fma, [rv, m1, qv[t]])])
                    sums[n] = builder.fadd(accs[n], diff)
            b_next = builder.add(b, ir.Constant(i64, 1), flags=["nuw", "nsw"])
            b.add_incoming(b_next, loop)
            for phi, s in zip(accs, sums, strict=True):
                phi.add_incoming(s, loop)
            builder.cbranch(builder.icmp_signed("<", b_next, nb), loop, done)

            builder.position_at_end(done)
            finals = []
            for s0, s in zip(start, sums, strict=True):  # the phis first, then the stores
                final = builder.phi(vec_t)
                final.add_incoming(s0, entry)
                final.add_incoming(s, loop)
                finals.append(final)
            for final, ptr in zip(finals, acc_ptrs, strict=True):
                builder.store(final, ptr, align=4)
            return context.get_dummy_value()

        return sig, codegen

    return l1_acc


_l1_acc_2x4 = _make_l1_acc(MQ, NR)
_l1_acc_1x4 = _make_l1_acc(1, NR)
_l1_acc_2x1 = _make_l1_acc(MQ, 1)
_l1_acc_1x1 = _make_l1_acc(1, 1)


@jit_parallel
def _l1_tiles(q, r, out, negate, span, tile_q, tile_r, minus_one):
    """``out[i, j] = L1(q[i], r[j])`` (``-L1`` with ``negate``) in faiss's AVX2 order, in tiles
    of ``tile_q`` x ``tile_r`` pairs in parallel; the micro-kernels sum ``span`` floats (a
    multiple of 8) per call."""
    n_q, d = q.shape
    n_r = r.shape[0]
    n8 = d // LANES
    m = n8 * LANES  # the blocks of 8 (step 1); steps 2-5 below
    tiles_q = (n_q + tile_q - 1) // tile_q
    tiles_r = (n_r + tile_r - 1) // tile_r
    for t in prange(tiles_q * tiles_r):
        i0 = (t // tiles_r) * tile_q
        i1 = min(n_q, i0 + tile_q)
        j0 = (t % tiles_r) * tile_r
        j1 = min(n_r, j0 + tile_r)
        ld = j1 - j0
        acc = np.zeros(((i1 - i0) * ld, LANES), dtype=np.float32)
        for k0 in range(0, m, span):
            nb = min(span, m - k0) // LANES
            j = j0
            while j < j1:
                u = NR if j + NR <= j1 else 1
                i = i0
                while i < i1:
                    a = (i - i0) * ld + (j - j0)
                    if i + MQ <= i1:
                        if u == NR:
                            _l1_acc_2x4(q, i, r, j, k0, nb, acc, a, ld, minus_one)
                        else:
                            _l1_acc_2x1(q, i, r, j, k0, nb, acc, a, ld, minus_one)
                        i += MQ
                    else:
                        if u == NR:
                            _l1_acc_1x4(q, i, r, j, k0, nb, acc, a, ld, minus_one)
                        else:
                            _l1_acc_1x1(q, i, r, j, k0, nb, acc, a, ld, minus_one)
                        i += 1
                j += u
        for i in range(i0, i1):
            for j in range(j0, j1):
                a = (i - i0) * ld + (j - j0)
                h0 = acc[a, 0] + acc[a, 4]  # step 2
                h1 = acc[a, 1] + acc[a, 5]
                h2 = acc[a, 2] + acc[a, 6]
                h3 = acc[a, 3] + acc[a, 7]
                k = m
                if d - k >= 4:  # step 3
                    h0 = h0 + abs(q[i, k] - r[j, k])
                    h1 = h1 + abs(q[i, k + 1] - r[j, k + 1])
                    h2 = h2 + abs(q[i, k + 2] - r[j, k + 2])
                    h3 = h3 + abs(q[i, k + 3] - r[j, k + 3])
                    k += 4
                s = (h0 + h2) + (h1 + h3)  # step 4
                while k < d:  # step 5
                    s = s + abs(q[i, k] - r[j, k])
                    k += 1
                out[i, j] = -s if negate else s


def _launch(q: np.ndarray, r: np.ndarray, out: np.ndarray, negate: bool, threads: int) -> None:
    """Run the kernel in up to ``threads`` numba threads (as :mod:`vprscale.baselines.sadkernel`
    launches its own: :func:`~vprscale.baselines.sadkernel.kernel_threads`,
    :func:`~vprscale.baselines.sadkernel.launch`)."""
    n_q, d = q.shape
    n_r = r.shape[0]
    tiles = -(-n_q // TILE_QUERIES) * -(-n_r // TILE_REFERENCES)
    n_threads = kernel_threads(threads, tiles, n_q * n_r * max(d, 1), _WORK_PER_THREAD)
    launch(_l1_tiles, n_threads, q, r, out, negate, SPAN, TILE_QUERIES, TILE_REFERENCES, MINUS_ONE)


def _rows(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x)
    if x.ndim != 2:
        raise ValueError(f"{name} rows must be a 2-D (N, d) array; got shape {x.shape}")
    return np.ascontiguousarray(x, dtype=np.float32)


def l1_distances(
    query: np.ndarray,
    reference: np.ndarray,
    threads: int = 1,
    out: np.ndarray | None = None,
    negate: bool = False,
) -> np.ndarray:
    """float32 L1 distances between every query row and every reference row, as faiss's.

    Args:
        query: ``(Q, d)`` rows (converted to C-contiguous float32, as faiss does).
        reference: ``(R, d)`` rows.
        threads: numba threads (at most ``NUMBA_NUM_THREADS``, by default the CPU count).
        out: optional C-contiguous ``(Q, R)`` float32 array to write into (returned).
        negate: write ``-L1`` instead (exact: a sign flip), the similarity convention of
            :func:`vprscale.match.similarity.similarity_matrix`.

    Returns:
        ``(Q, R)`` float32 ``L1[q, r] = sum_k |query[q, k] - reference[r, k]|`` with the roundings
        of ``faiss.pairwise_distances(query, reference, metric=faiss.METRIC_L1)`` on an AVX2
        machine (module docstring); 0 where ``d == 0``.
    """
    check_threads(threads)
    q, r = _rows(query, "query"), _rows(reference, "reference")
    if q.shape[1] != r.shape[1]:
        raise ValueError(f"query and reference rows differ in length: {q.shape[1]} vs {r.shape[1]}")
    shape = (q.shape[0], r.shape[0])
    if out is None:
        out = np.empty(shape, dtype=np.float32)
    elif out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(
            f"out must be a C-contiguous float32 array of shape {shape}; got {out.dtype} of "
            f"shape {out.shape}"
        )
    if shape[0] and shape[1]:
        _launch(q, r, out, bool(negate), threads)
    return out
