"""Exact Euclidean distance transforms of a batch of voxel grids, compiled (numba), on every core.

Algorithm 1 needs a signed distance per sampled shape (20 grids of 80^3). The
``edt`` package and scipy compute one grid at a time on one core: 30-50 ms a
grid here, and threads did not help (measured: 0.75 s for 20 grids on 2
threads, against 0.70 s one after another). These loops run the lines of all
the shapes at once, spread over the cores: the same separable transform (a
1-D distance along the last axis, then the lower envelope of parabolas along
the other two, Felzenszwalb and Huttenlocher 2012), with identical squared
distances (integers in float32).
"""

from __future__ import annotations

import numba
import numpy as np

FAR = np.float32(1e20)   # "no feature on this line yet": larger than any squared distance in a grid


@numba.njit(cache=True, inline="always")
def _parabola_envelope(f, n, out, sites, bounds):
    """Squared distance transform of one line: out[q] = min_p (q - p)^2 + f[p] over finite f[p]."""
    k = -1
    for q in range(n):
        if f[q] >= FAR:
            continue
        if k < 0:
            k = 0
            sites[0] = q
            bounds[0] = -FAR
            bounds[1] = FAR
            continue
        # Where the parabola from q overtakes the last one kept; earlier ones it hides are dropped.
        p = sites[k]
        s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
        while s <= bounds[k]:
            k -= 1
            p = sites[k]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
        k += 1
        sites[k] = q
        bounds[k] = s
        bounds[k + 1] = FAR
    if k < 0:
        for q in range(n):
            out[q] = FAR
        return
    k = 0
    for q in range(n):
        while bounds[k + 1] < q:
            k += 1
        p = sites[k]
        out[q] = (q - p) * (q - p) + f[p]


@numba.njit(cache=True)
def _envelope_columns(plane):
    """Each column of a 2-D view (L x C) through ``_parabola_envelope``, in place."""
    L, C = plane.shape
    f = np.empty(L, np.float32)
    o = np.empty(L, np.float32)
    sites = np.empty(L, np.int64)
    bounds = np.empty(L + 1, np.float64)
    for c in range(C):
        for i in range(L):
            f[i] = plane[i, c]
        _parabola_envelope(f, L, o, sites, bounds)
        for i in range(L):
            plane[i, c] = o[i]


@numba.njit(parallel=True, cache=True, nogil=True)
def squared_distances(feature):
    """Squared distance (in voxels) from every voxel centre to the nearest feature voxel's centre,
    for a batch of grids (S x A x B x C bool). A grid with no feature gives FAR everywhere."""
    S, A, B, C = feature.shape
    d = np.empty((S, A, B, C), np.float32)
    # Along the last (contiguous) axis: the nearest feature on the line, by one sweep each way.
    for t in numba.prange(S * A):
        s, a = t // A, t % A
        for b in range(B):
            last = -1
            for c in range(C):
                if feature[s, a, b, c]:
                    last = c
                d[s, a, b, c] = np.float32(c - last) if last >= 0 else FAR
            last = -1
            for c in range(C - 1, -1, -1):
                if feature[s, a, b, c]:
                    last = c
                if last >= 0 and last - c < d[s, a, b, c]:
                    d[s, a, b, c] = np.float32(last - c)
            for c in range(C):
                x = d[s, a, b, c]
                d[s, a, b, c] = x * x if x < FAR else FAR
    # Along the middle axis, then the first: parabola envelopes of the partial squared distances,
    # one plane of lines at a time (d[s, a] holds B-long lines, d[s, :, b] A-long ones).
    for t in numba.prange(S * A):
        _envelope_columns(d[t // A, t % A])
    for t in numba.prange(S * B):
        _envelope_columns(d[t // B, :, t % B])
    return d


@numba.njit(parallel=True, cache=True, nogil=True)
def combine_signed(occupied, outside_sq, inside_sq, voxel_size, out):
    """Signed distance at voxel centres from the two squared transforms, less half a voxel:
    sqrt(outside) - 1/2 outside the solid, 1/2 - sqrt(inside) in it (metres)."""
    S, A, B, C = occupied.shape
    h = np.float32(voxel_size)
    for t in numba.prange(S * A):
        s, a = t // A, t % A
        for b in range(B):
            for c in range(C):
                if occupied[s, a, b, c]:
                    out[s, a, b, c] = (np.float32(0.5) - np.sqrt(inside_sq[s, a, b, c])) * h
                else:
                    out[s, a, b, c] = (np.sqrt(outside_sq[s, a, b, c]) - np.float32(0.5)) * h
