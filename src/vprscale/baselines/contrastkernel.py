"""The improved SeqSLAM's local contrast enhancement, compiled: bit for bit the numpy code's result.

:func:`enhance_rows` computes, for every row of a float32 difference matrix, exactly what the
numpy code (:func:`vprscale.baselines.seqslam._enhance_contrast_numpy`, which
:func:`~vprscale.baselines.seqslam.enhance_contrast` was) computes before its final shift by the
minimum, in the same float64 operations in the same order, so that the improved variant's matches
and numbers do not change:

1. the row's mean as numpy's ``x.astype(float64).mean()`` computes it: numpy's pairwise sum
   (:func:`_pairwise_sum`, numpy's ``pairwise_sum_DOUBLE`` of ``loops_utils.h.src`` rewritten:
   under 8 elements one at a time, up to 128 in eight interleaved partial sums, above that the
   two halves, split at a multiple of 8, summed alone), divided by the count;
2. ``x - mean``; the running sums of it and of its square (``np.cumsum``: strictly in order);
3. per column, the window's sums from the running sums, its mean and unbiased variance, the
   same relative flatness guard, and ``(x - mean) / std`` (0 for a flat window), rounded to
   float32.

numba without fastmath keeps every float64 operation as written (no reassociation, no fused
multiply-add), so the results are the numpy code's on any x86 CPU; ``tests/test_seqslam.py``
checks them bit for bit. Rows are shared by the threads (``prange``); every row is computed by
one thread in one order, so the result does not depend on the number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from vprscale.baselines.sadkernel import jit_parallel, kernel_threads, launch

PW_BLOCKSIZE = 128  # numpy's pairwise-summation block
_WORK_PER_THREAD = 1 << 18  # matrix entries (well under a millisecond) per extra thread


@njit(cache=True, nogil=True)
def _block_sum(a, lo, n):
    """numpy's ``pairwise_sum_DOUBLE`` of ``float64(a[lo:lo + n])`` for ``n <= 128``."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += np.float64(a[i])
        return res
    r0 = np.float64(a[lo])
    r1 = np.float64(a[lo + 1])
    r2 = np.float64(a[lo + 2])
    r3 = np.float64(a[lo + 3])
    r4 = np.float64(a[lo + 4])
    r5 = np.float64(a[lo + 5])
    r6 = np.float64(a[lo + 6])
    r7 = np.float64(a[lo + 7])
    i = 8
    stop = n - n % 8
    while i < stop:
        r0 += np.float64(a[lo + i])
        r1 += np.float64(a[lo + i + 1])
        r2 += np.float64(a[lo + i + 2])
        r3 += np.float64(a[lo + i + 3])
        r4 += np.float64(a[lo + i + 4])
        r5 += np.float64(a[lo + i + 5])
        r6 += np.float64(a[lo + i + 6])
        r7 += np.float64(a[lo + i + 7])
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += np.float64(a[lo + i])
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise_sum(a, n):
    """numpy's ``pairwise_sum_DOUBLE`` of ``float64(a[:n])``: its recursion (``n > 128``: the
    first ``n2 = n // 2 - (n // 2) % 8`` elements and the rest, summed alone and added) walked
    with an explicit stack (numba's parallel kernels cannot call a recursive function)."""
    if n <= PW_BLOCKSIZE:
        return _block_sum(a, 0, n)
    depth = 64  # halving from n <= 2**63 reaches 128 within 57 levels
    los = np.empty(depth, dtype=np.int64)
    ns = np.empty(depth, dtype=np.int64)
    states = np.empty(depth, dtype=np.int64)  # 0: left half next, 1: right half next, 2: add
    partial = np.empty(depth + 1, dtype=np.float64)
    sp, rp = 1, 0
    los[0], ns[0], states[0] = 0, n, 0
    while sp > 0:
        t = sp - 1
        lo, m = los[t], ns[t]
        if m <= PW_BLOCKSIZE:
            partial[rp] = _block_sum(a, lo, m)
            rp += 1
            sp -= 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        if states[t] == 0:
            states[t] = 1
            los[sp], ns[sp], states[sp] = lo, n2, 0
            sp += 1
        elif states[t] == 1:
            states[t] = 2
            los[sp], ns[sp], states[sp] = lo + n2, m - n2, 0
            sp += 1
        else:
            rp -= 1
            partial[rp - 1] = partial[rp - 1] + partial[rp]
            sp -= 1
    return partial[0]


@njit(cache=True, nogil=True)
def row_mean(row):
    """``float64(row).mean()`` as numpy computes it (``row`` a 1-D real array)."""
    n = row.shape[0]
    return _pairwise_sum(row, n) / np.float64(n)


@jit_parallel
def _enhance_rows(D, lo, hi, inv_count, inv_dof, out):
    n_q, n_r = D.shape
    for q in prange(n_q):
        row = D[q]
        m = row_mean(row)
        c1 = np.empty(n_r + 1, dtype=np.float64)
        c2 = np.empty(n_r + 1, dtype=np.float64)
        c1[0] = 0.0
        c2[0] = 0.0
        v = np.float64(row[0]) - m  # np.cumsum starts from the first element, not from 0 + it
        c1[1] = v
        c2[1] = v * v
        for r in range(1, n_r):
            v = np.float64(row[r]) - m
            c1[r + 1] = c1[r] + v
            c2[r + 1] = c2[r] + v * v
        for r in range(n_r):
            s1 = c1[hi[r]] - c1[lo[r]]
            s2 = c2[hi[r]] - c2[lo[r]]
            mean = s1 * inv_count[r]
            var = (s2 - s1 * mean) * inv_dof[r]
            if var <= 1e-12 * (s2 * inv_count[r]) + 1e-300:
                out[q, r] = 0.0
            else:  # the centred value again: the same float64 subtraction, the same bits
                out[q, r] = np.float32(((np.float64(row[r]) - m) - mean) / np.sqrt(var))


def enhance_rows(
    D: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    inv_count: np.ndarray,
    inv_dof: np.ndarray,
    out: np.ndarray,
    threads: int,
) -> None:
    """``out[q, r]``: the contrast-enhanced ``D[q, r]`` before the shift by the minimum (see
    module), for a C-contiguous ``(Q, R)`` ``D`` (float32, the difference matrices; any real
    dtype is read as float64, as numpy's ``astype``) and the windows' int64 bounds ``lo``,
    ``hi`` (``R`` each) and float64 ``1 / count`` and ``1 / (count - 1)`` (0 for one element),
    in up to ``threads`` threads."""
    n_q, n_r = D.shape
    n_threads = kernel_threads(threads, n_q, n_q * n_r, _WORK_PER_THREAD)
    launch(_enhance_rows, n_threads, D, lo, hi, inv_count, inv_dof, out)
