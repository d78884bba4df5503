"""The grasp wrench space of many grasps at once, compiled: exact epsilon without whole hulls, and volume.

epsilon is the distance from the origin to the boundary of the grasp wrench
space P = conv(W). A full 6-D hull of 24-56 cone-edge wrenches has about a
thousand facets (qhull: ~4 ms), but only the facets near the origin matter.
So, as the expanding-polytope method of collision detection (and Zheng's
grasp-quality algorithm) does, this grows an inner polytope Q = conv(subset of
W) towards the origin, adding at each step the wrench that lies furthest
beyond the facet in question:

* while the origin is outside Q: the facet it lies beyond most. If no wrench
  lies beyond that plane, the plane separates the origin from P: no force
  closure, epsilon = 0.
* once the origin is inside Q: the nearest facet. If no wrench lies beyond
  it, that facet's plane supports P, so its distance is epsilon exactly
  (Q inside P gives the lower bound, the supporting plane the upper one).

Each answer carries that certificate; Q's facet planes are checked before it
is trusted. Anything unusual (near-degenerate facets, too many facets) is
reported so the caller can fall back to qhull. Wrenches are joggled by 1e-7 of
their scale (as qhull's QJ does, more coarsely) so the eight coplanar edges of
one friction cone never make degenerate facets.

The volume does need the whole hull: the same facet machinery runs as
quickhull (every outside wrench assigned to a facet it lies beyond, the
farthest added first), then sums the simplices from an interior point to each
facet. About 3.5x faster than scipy's qhull here, and it agrees to ~1e-6.

Facets are simplices with neighbour links; a new facet's plane is taken from
the pencil of its two old neighbours' planes (cheap), or solved from its
vertices when those are nearly coplanar. Compiled with numba; grasps are spread
over the cores.
"""

from __future__ import annotations

import numba
import numpy as np

OK, NO_CLOSURE, DEGENERATE, FAILED = 0, 1, 2, 3
JOGGLE = 1e-7
ZERO = 10 * JOGGLE  # epsilon below this (relative to the wrench scale) is no force closure
CONVERGED = JOGGLE  # stop once the nearest facet is within this of supporting the whole space
MAX_FACETS = 16384
_BASE = 256  # vertex-index base for ridge keys: at most 255 wrenches (4 indices of 8 bits in a key)
_TABLE = 16384  # hash table slots for matching the new facets' ridges (power of two)


@numba.njit(cache=True, inline="always")
def _dot(a, b) -> float:
    s = 0.0
    for j in range(a.shape[0]):
        s += a[j] * b[j]
    return s


# Row helpers index 2-D arrays directly: a row view per product would cost an atomic
# reference count each, which is most of the time of these tiny 6-D products.
@numba.njit(cache=True, inline="always")
def _rowdot(A, i, B, j) -> float:
    s = 0.0
    for c in range(6):
        s += A[i, c] * B[j, c]
    return s


@numba.njit(cache=True, inline="always")
def _rowvec(A, i, v) -> float:
    s = 0.0
    for c in range(6):
        s += A[i, c] * v[c]
    return s


@numba.njit(cache=True, inline="always")
def _orthogonalise(v, B, k):
    """v minus its projection on the orthonormal rows B[:k] (twice, for stability); returns |v|."""
    for _ in range(2):
        for j in range(k):
            d = _rowvec(B, j, v)
            for c in range(v.shape[0]):
                v[c] -= d * B[j, c]
    return np.sqrt(_dot(v, v))


@numba.njit(cache=True)
def cone_wrenches(points, normals, centroid, max_radius, mu, edges):
    """Cone-edge wrenches (K*edges x 6) exactly as ``quality.contact_wrenches`` builds them."""
    K = points.shape[0]
    W = np.empty((K * edges, 6))
    n, lever, ref, t1, t2 = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(K):
        norm_n = np.sqrt(_dot(normals[i], normals[i]))
        for c in range(3):
            n[c] = -normals[i, c] / norm_n
            lever[c] = points[i, c] - centroid[c]
        found = False
        for r in range(2):
            for c in range(3):
                ref[c] = lever[c] if r == 0 else points[(i + 1) % K, c] - points[i, c]
            along = _dot(ref, n)
            for c in range(3):
                t1[c] = ref[c] - along * n[c]
            tn = np.sqrt(_dot(t1, t1))
            if tn > 1e-6 * max(np.sqrt(_dot(ref, ref)), 1e-12):
                for c in range(3):
                    t1[c] /= tn
                found = True
                break
        if not found:  # n x helper
            if abs(n[0]) < 0.9:
                t1[0], t1[1], t1[2] = 0.0, n[2], -n[1]
            else:
                t1[0], t1[1], t1[2] = -n[2], 0.0, n[0]
            tn = np.sqrt(_dot(t1, t1))
            for c in range(3):
                t1[c] /= tn
        t2[0] = n[1] * t1[2] - n[2] * t1[1]
        t2[1] = n[2] * t1[0] - n[0] * t1[2]
        t2[2] = n[0] * t1[1] - n[1] * t1[0]
        for e in range(edges):
            a = 2 * np.pi * e / edges
            ca, sa = np.cos(a), np.sin(a)
            row = W[i * edges + e]
            for c in range(3):
                row[c] = n[c] + mu * (ca * t1[c] + sa * t2[c])
            row[3] = (lever[1] * row[2] - lever[2] * row[1]) / max_radius
            row[4] = (lever[2] * row[0] - lever[0] * row[2]) / max_radius
            row[5] = (lever[0] * row[1] - lever[1] * row[0]) / max_radius
    return W


@numba.njit(cache=True)
def _plane(W, verts, interior, tiny, B, v, normal):
    """Unit outward normal (into ``normal``) and offset of the hyperplane through 6 wrenches;
    ok=False when they are affinely dependent."""
    q0 = W[verts[0]]
    for k in range(5):
        q = W[verts[k + 1]]
        for c in range(6):
            v[c] = q[c] - q0[c]
        nv = _orthogonalise(v, B, k)
        if nv < tiny:
            return 0.0, False
        for c in range(6):
            B[k, c] = v[c] / nv
    best = -1.0
    for axis in range(6):  # the coordinate axis least in the span gives the best-conditioned normal
        for c in range(6):
            v[c] = 0.0
        v[axis] = 1.0
        nr = _orthogonalise(v, B, 5)
        if nr > best:
            best = nr
            for c in range(6):
                normal[c] = v[c] / nr
    b = _dot(normal, q0)
    if _dot(normal, interior) > b:
        for c in range(6):
            normal[c] = -normal[c]
        b = -b
    return b, True


def _regular_simplex_directions() -> np.ndarray:
    """The 7 unit vertex directions of a regular simplex centred on the origin of R^6."""
    centred = np.eye(7) - 1.0 / 7
    basis = np.linalg.svd(centred)[2][:6]     # an orthonormal basis of the plane sum(x) = 0
    d = centred @ basis.T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


_SIMPLEX_DIRECTIONS = _regular_simplex_directions()


@numba.njit(cache=True)
def _initial_simplex(W, tiny):
    """Seven affinely independent wrenches: the support points in the directions of a regular
    simplex (a start that holds the origin whenever the wrench space is round enough), or,
    when those repeat or are flat, the greedily farthest-apart ones. -1s if W spans < 6 dimensions."""
    N = W.shape[0]
    chosen = np.full(7, -1, np.int64)
    for d in range(7):
        best, arg = -np.inf, 0
        for i in range(N):
            s = _rowdot(_SIMPLEX_DIRECTIONS, d, W, i)
            if s > best:
                best, arg = s, i
        chosen[d] = arg
    if _affinely_independent(W, chosen, tiny):
        return chosen
    return _farthest_apart(W, tiny)


@numba.njit(cache=True)
def _affinely_independent(W, chosen, tiny):
    B = np.empty((6, 6))
    v = np.empty(6)
    for k in range(1, 7):
        for c in range(6):
            v[c] = W[chosen[k], c] - W[chosen[0], c]
        d = _orthogonalise(v, B, k - 1)
        if d < tiny:
            return False
        for c in range(6):
            B[k - 1, c] = v[c] / d
    return True


@numba.njit(cache=True)
def _farthest_apart(W, tiny):
    N = W.shape[0]
    chosen = np.full(7, -1, np.int64)
    centre = np.zeros(6)
    for i in range(N):
        for c in range(6):
            centre[c] += W[i, c] / N
    v = np.empty(6)
    best, arg = -1.0, 0
    for i in range(N):
        for c in range(6):
            v[c] = W[i, c] - centre[c]
        d = _dot(v, v)
        if d > best:
            best, arg = d, i
    chosen[0] = arg
    B = np.empty((6, 6))
    q0 = W[arg]
    for k in range(1, 7):
        best, arg = -1.0, -1
        for i in range(N):
            for c in range(6):
                v[c] = W[i, c] - q0[c]
            d = _orthogonalise(v, B, k - 1)
            if d > best:  # keep its residual: the next basis row
                best, arg = d, i
                for c in range(6):
                    B[k - 1, c] = v[c]
        if best < tiny:
            return np.full(7, -1, np.int64)
        chosen[k] = arg
        for c in range(6):
            B[k - 1, c] /= best
    return chosen


@numba.njit(cache=True)
def _workspace():
    """Facets: sorted vertex ids ``fv``, the neighbour across the ridge opposite each vertex
    ``nb``, outward unit normal ``fn`` and offset ``fb`` (inside: fn.x <= fb), ``alive``;
    then scratch for the visible patch and the ridge matching."""
    return (np.empty((MAX_FACETS, 6), np.int64), np.empty((MAX_FACETS, 6), np.int64), np.empty((MAX_FACETS, 6)),
            np.empty(MAX_FACETS), np.zeros(MAX_FACETS, np.bool_), np.zeros(MAX_FACETS, np.int64),
            np.empty(MAX_FACETS, np.int64), np.empty(MAX_FACETS, np.int64), np.empty(_TABLE, np.int64),
            np.empty(_TABLE, np.int64), np.full(_TABLE, -1, np.int64), np.empty(_TABLE, np.int64),
            np.empty(_TABLE, np.int64), np.empty(MAX_FACETS))


@numba.njit(cache=True)
def _start(W, work):
    """The first simplex's seven facets; returns (scale, status, which wrenches are used, an
    interior point)."""
    fv, nb, fn, fb, alive, stamp = work[0], work[1], work[2], work[3], work[4], work[5]
    N = W.shape[0]
    used = np.zeros(N, np.bool_)
    interior = np.zeros(6)
    if N < 7 or N >= _BASE:
        return 0.0, DEGENERATE, used, interior
    scale = 0.0
    for i in range(N):
        for j in range(6):
            scale = max(scale, abs(W[i, j]))
    simplex = _initial_simplex(W, 1e-6 * scale)
    if simplex[0] < 0:
        return scale, DEGENERATE, used, interior
    for k in range(7):
        for c in range(6):
            interior[c] += W[simplex[k], c] / 7
    # Barycentric coordinates: lambda = inv([v_0 .. v_6; 1 .. 1]) [x; 1]; facet a (leaving out
    # vertex a) is lambda_a = 0, with the simplex on its positive side.
    M = np.ones((7, 7))
    for a in range(7):
        used[simplex[a]] = True
        for c in range(6):
            M[c, a] = W[simplex[a], c]
    inv = np.linalg.inv(M)
    for a in range(7):
        norm = np.sqrt(_dot(inv[a, :6], inv[a, :6]))
        if norm < 1e-12:
            return scale, FAILED, used, interior
        m = 0
        for k in range(7):
            if k != a:
                fv[a, m] = simplex[k]
                m += 1
        fv[a].sort()
        for c in range(6):
            fn[a, c] = -inv[a, c] / norm
        fb[a], alive[a], stamp[a] = inv[a, 6] / norm, True, 0
    for a in range(7):
        for k in range(6):
            for a2 in range(7):
                if simplex[a2] == fv[a, k]:
                    nb[a, k] = a2
    return scale, OK, used, interior


@numba.njit(cache=True)
def _add_point(W, arg, target, gap, nf, it, work, interior, scale):
    """Add wrench ``arg`` (``gap`` beyond facet ``target``): drop the facets it sees and cone
    their horizon to it. Returns (facet count, first new facet, ok)."""
    fv, nb, fn, fb, alive, stamp, queue, visible, keys, owner, table_key, table_owner, slots, gval = work
    tiny, tol = 1e-9 * scale, 1e-10 * scale
    p = W[arg]
    B, v = np.empty((5, 6)), np.empty(6)
    # The facets the new wrench sees: a connected patch around the target. stamp: +it
    # seen from the wrench, -it looked at and not seen; gval: how far the wrench is beyond.
    stamp[target], gval[target] = it, gap
    queue[0], head, tail, nv = target, 0, 1, 0
    while head < tail:
        f = queue[head]
        head += 1
        visible[nv] = f
        nv += 1
        for k in range(6):
            h = nb[f, k]
            if stamp[h] == it or stamp[h] == -it:
                continue
            gval[h] = _rowvec(fn, h, p) - fb[h]
            if gval[h] > tol:
                stamp[h] = it
                queue[tail] = h
                tail += 1
            else:
                stamp[h] = -it
    # Cone the patch's horizon to the new wrench. A new facet's plane is the member
    # of the pencil of its two old neighbours' planes that passes through the wrench.
    first, nk = nf, 0
    for a in range(nv):
        f = visible[a]
        gf = gval[f]
        for k in range(6):
            h = nb[f, k]
            if stamp[h] == it:
                continue
            if nf >= MAX_FACETS:
                return nf, first, False
            q = nf
            nf += 1
            # Vertices: the ridge (f without its k-th vertex) plus the new wrench, sorted.
            m, placed = 0, False
            for j in range(6):
                if j == k:
                    continue
                if not placed and arg < fv[f, j]:
                    fv[q, m] = arg
                    m += 1
                    placed = True
                fv[q, m] = fv[f, j]
                m += 1
            if not placed:
                fv[q, 5] = arg
            gh = gval[h]
            norm = 0.0
            for c in range(6):
                v[c] = gf * fn[h, c] - gh * fn[f, c]
                norm += v[c] * v[c]
            norm = np.sqrt(norm)
            if norm > 1e-4 * (abs(gf) + abs(gh)):
                bq = (gf * fb[h] - gh * fb[f]) / norm
                for c in range(6):
                    fn[q, c] = v[c] / norm
            else:  # f and h nearly coplanar: the pencil is ill-conditioned, solve from the vertices
                bq, ok = _plane(W, fv[q], interior, tiny, B, v, fn[q])
                if not ok:
                    return nf, first, False
            if _rowvec(fn, q, interior) > bq:
                return nf, first, False
            fb[q], alive[q], stamp[q] = bq, True, 0
            for j in range(6):
                if fv[q, j] == arg:
                    nb[q, j] = h  # across the old ridge: the facet that stays
                else:  # across the ridge opposite fv[q, j]: another new facet, matched below
                    key = 0
                    for jj in range(6):
                        if jj != j and fv[q, jj] != arg:
                            key = key * _BASE + fv[q, jj]
                    if nk >= _TABLE // 2:
                        return nf, first, False
                    keys[nk], owner[nk] = key, q * 6 + j
                    nk += 1
            for j in range(6):
                if nb[h, j] == f:
                    nb[h, j] = q
    if not _match_ridges(keys, owner, nk, nb, table_key, table_owner, slots):
        return nf, first, False  # the horizon is not a closed manifold
    for a in range(nv):
        alive[visible[a]] = False
    return nf, first, True


@numba.njit(cache=True)
def _epsilon(W, work, directions):
    """The expanding inner polytope, towards the origin only. On an answer (OK or NO_CLOSURE),
    ``directions`` (D x 6) gets the unit normals of Q's D nearest facets (``_nearest_normals``)."""
    fv, fn, fb, alive = work[0], work[2], work[3], work[4]
    N = W.shape[0]
    scale, status, used, interior = _start(W, work)
    if status != OK:
        return 0.0, status
    tol, nf = 1e-10 * scale, 7
    for it in range(1, N + 2):
        # The facet to test: the one the origin lies beyond most, else the nearest.
        target, lowest = -1, np.inf
        for f in range(nf):
            if alive[f] and fb[f] < lowest:
                lowest, target = fb[f], f
        support, arg = -np.inf, -1
        for i in range(N):
            s = _rowdot(fn, target, W, i)
            if s > support:
                support, arg = s, i
        if support <= fb[target] + max(tol, CONVERGED * scale):
            if not _planes_hold(W, fv, fn, fb, alive, nf, 100 * tol):
                return 0.0, FAILED
            _nearest_normals(fn, fb, alive, nf, directions)
            if fb[target] <= ZERO * scale:  # on the boundary, to within the joggle
                return 0.0, NO_CLOSURE
            return fb[target], OK
        if used[arg]:
            return 0.0, FAILED  # a vertex of Q beyond one of its own facets: numerically broken
        nf, _, ok = _add_point(W, arg, target, support - fb[target], nf, it, work, interior, scale)
        if not ok:
            return 0.0, FAILED
        used[arg] = True
    return 0.0, FAILED


@numba.njit(cache=True)
def _nearest_normals(fn, fb, alive, nf, directions):
    """The normals of the D alive facets with the smallest offsets, nearest first (ties by facet
    index), into ``directions`` (rows past the facet count stay zero): one pass, keeping the D
    best so far in order."""
    D = directions.shape[0]
    if D == 0:
        return
    best = np.empty(D, np.int64)
    kept = 0
    for f in range(nf):
        if not alive[f] or (kept == D and fb[f] >= fb[best[D - 1]]):
            continue
        k = min(kept, D - 1)   # insertion: shift the worse ones down one place
        while k > 0 and fb[best[k - 1]] > fb[f]:
            best[k] = best[k - 1]
            k -= 1
        best[k] = f
        kept = min(kept + 1, D)
    for d in range(kept):
        for c in range(6):
            directions[d, c] = fn[best[d], c]


@numba.njit(cache=True)
def _whole_hull(W, work):
    """Quickhull: every wrench outside the hull so far is assigned to one facet it lies
    beyond; the farthest is added, and the wrenches of the facets it removes are handed
    to the new facets (or found inside for good). Returns (volume, status): the volume sums
    the simplices joining an interior point to every facet. (epsilon comes from ``_epsilon``,
    whose answer is certified; a whole hull's nearest facet is not checked that way.)"""
    fv, fn, fb, alive, stamp = work[0], work[2], work[3], work[4], work[5]
    N = W.shape[0]
    scale, status, used, interior = _start(W, work)
    if status != OK:
        return 0.0, status
    tol, nf = 1e-10 * scale, 7
    outside = np.full(N, -1, np.int64)
    beyond = np.zeros(N)
    for i in range(N):
        if not used[i]:
            _assign(W, i, 0, nf, fn, fb, outside, beyond, tol)
    for it in range(1, N + 1):
        arg = -1
        for i in range(N):
            if outside[i] >= 0 and (arg < 0 or beyond[i] > beyond[arg]):
                arg = i
        if arg < 0:
            break
        nf, first, ok = _add_point(W, arg, outside[arg], beyond[arg], nf, it, work, interior, scale)
        if not ok:
            return 0.0, FAILED
        used[arg], outside[arg] = True, -1
        for i in range(N):  # the removed facets (stamp +it) hand their wrenches to the new ones
            if outside[i] >= 0 and stamp[outside[i]] == it:
                _assign(W, i, first, nf, fn, fb, outside, beyond, tol)
    if not _planes_hold(W, fv, fn, fb, alive, nf, 100 * tol):
        return 0.0, FAILED
    volume = 0.0
    M = np.empty((6, 6))
    for f in range(nf):
        if alive[f]:
            volume += _simplex_volume(W, fv[f], interior, M)
    return volume, OK


@numba.njit(cache=True)
def _assign(W, i, lo, hi, fn, fb, outside, beyond, tol):
    """Hand wrench i to the first facet in [lo, hi) it lies beyond, or mark it inside."""
    outside[i] = -1
    for f in range(lo, hi):
        g = _rowdot(fn, f, W, i) - fb[f]
        if g > tol:
            outside[i], beyond[i] = f, g
            return


@numba.njit(cache=True)
def _simplex_volume(W, verts, apex, M):
    """|det(v_k - apex)| / 6!: the simplex of one facet and an interior point (Gaussian elimination)."""
    for r in range(6):
        for c in range(6):
            M[r, c] = W[verts[r], c] - apex[c]
    det = 1.0
    for col in range(6):
        piv = col
        for r in range(col + 1, 6):
            if abs(M[r, col]) > abs(M[piv, col]):
                piv = r
        if M[piv, col] == 0.0:
            return 0.0
        if piv != col:
            for c in range(6):
                M[col, c], M[piv, c] = M[piv, c], M[col, c]
        det *= M[col, col]
        for r in range(col + 1, 6):
            factor = M[r, col] / M[col, col]
            for c in range(col, 6):
                M[r, c] -= factor * M[col, c]
    return abs(det) / 720.0


@numba.njit(cache=True)
def _match_ridges(keys, owner, nk, nb, table_key, table_owner, slots):
    """Pair up the new facets across their shared ridges (each key exactly twice) with a hash table."""
    mask = _TABLE - 1
    ok = True
    n_slots = 0
    for a in range(nk):
        slot = (keys[a] * 2654435761) & mask
        while table_key[slot] != -1 and table_key[slot] != keys[a]:
            slot = (slot + 1) & mask
        if table_key[slot] == -1:
            table_key[slot], table_owner[slot] = keys[a], owner[a]
            slots[n_slots] = slot
            n_slots += 1
        elif table_owner[slot] >= 0:
            o1, o2 = table_owner[slot], owner[a]
            nb[o1 // 6, o1 % 6] = o2 // 6
            nb[o2 // 6, o2 % 6] = o1 // 6
            table_owner[slot] = -1  # matched
        else:
            ok = False  # a third facet on one ridge
    for a in range(n_slots):  # every key matched; leave the table empty for the next call
        if table_owner[slots[a]] >= 0:
            ok = False
        table_key[slots[a]] = -1
    return ok


@numba.njit(cache=True)
def _planes_hold(W, fv, fn, fb, alive, nf, tol):
    """Each facet's plane still passes through its own six vertices (planes are derived from
    their neighbours', so rounding could drift; the horizon matching already checks topology)."""
    for f in range(nf):
        if alive[f]:
            for j in range(6):
                if abs(_rowdot(fn, f, W, fv[f, j]) - fb[f]) > tol:
                    return False
    return True


@numba.njit(cache=True)
def _joggle(W, amount):
    """Deterministic pseudo-random perturbation (same for every call) of up to ``amount`` per coordinate."""
    out = W.copy()
    state = np.uint64(0x9E3779B97F4A7C15)
    for i in range(W.shape[0]):
        for j in range(6):
            state = state * np.uint64(6364136223846793005) + np.uint64(1442695040888963407)
            u = float(state >> np.uint64(11)) / 9007199254740992.0
            out[i, j] += amount * (2 * u - 1)
    return out


@numba.njit(cache=True)
def _grasp_wrenches(points, normals, in_contact, centroid, radius, mu, edges):
    """The joggled cone-edge wrenches of one grasp's contacts (None-like empty array if < 2)."""
    K = 0
    for li in range(in_contact.shape[0]):
        if in_contact[li]:
            K += 1
    if K < 2:
        return np.empty((0, 6))
    pts, nrm = np.empty((K, 3)), np.empty((K, 3))
    m = 0
    for li in range(in_contact.shape[0]):
        if in_contact[li]:
            pts[m], nrm[m] = points[li], normals[li]
            m += 1
    W = cone_wrenches(pts, nrm, centroid, radius, mu, edges)
    return _joggle(W, JOGGLE * np.max(np.abs(W)))


def joggled_wrenches(points: np.ndarray, normals: np.ndarray, in_contact: np.ndarray, centroid: np.ndarray,
                     radius: float, mu: float, edges: int) -> np.ndarray:
    """The cone-edge wrenches of one grasp exactly as the kernels see them, joggled (K*edges x 6;
    empty with fewer than two contacts): what the planner hands qhull when the kernel cannot answer."""
    return _grasp_wrenches(np.ascontiguousarray(points, np.float64), np.ascontiguousarray(normals, np.float64),
                           np.ascontiguousarray(in_contact, np.bool_), np.ascontiguousarray(centroid, np.float64),
                           float(radius), float(mu), int(edges))


@numba.njit(parallel=True, cache=True, nogil=True)
def _batch(points, normals, in_contact, centroids, radii, mu, edges, whole, directions):
    P = in_contact.shape[0]
    out = np.zeros(P)
    status = np.zeros(P, np.int64)
    chunks = min(P, 64)
    # numba hands each thread an equal run of chunks; a chunk takes every chunks-th grasp, so a
    # run of dear grasps (one candidate's shapes, say) is shared out instead of landing on one thread.
    for chunk in numba.prange(chunks):
        work = _workspace()
        for g in range(chunk, P, chunks):
            W = _grasp_wrenches(points[g], normals[g], in_contact[g], centroids[g], radii[g], mu, edges)
            if W.shape[0] == 0:  # fewer than two contacts
                status[g] = DEGENERATE if whole else NO_CLOSURE
            elif whole:
                out[g], status[g] = _whole_hull(W, work)
            else:
                out[g], status[g] = _epsilon(W, work, directions[g])
    return out, status


def epsilon_batch(points: np.ndarray, normals: np.ndarray, in_contact: np.ndarray, centroids: np.ndarray,
                  radii: np.ndarray, mu: float, edges: int, directions: int = 0
                  ) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """epsilon and status for P grasps: contacts and outward normals (P x L x 3, finite), their
    masks (P x L), each grasp's centroid (P x 3) and torque scale (P).

    With ``directions`` = D > 0, also the unit normals of the D facets nearest the origin when each
    answer was found (P x D x 6; zero rows where there is none, e.g. a pair handed back): a
    similar grasp's support in those directions bounds its epsilon (``support_bounds``)."""
    dirs = np.zeros((len(in_contact), directions, 6))
    eps, status = _batch(points, normals, in_contact, centroids, radii, float(mu), int(edges), False, dirs)
    return (eps, status, dirs) if directions else (eps, status)


def volume_batch(points: np.ndarray, normals: np.ndarray, in_contact: np.ndarray, centroids: np.ndarray,
                 radii: np.ndarray, mu: float, edges: int) -> tuple[np.ndarray, np.ndarray]:
    """Volume and status for P grasps, from each one's whole hull (inputs as ``epsilon_batch``)."""
    return _batch(points, normals, in_contact, centroids, radii, float(mu), int(edges), True,
                  np.zeros((len(in_contact), 0, 6)))


BOUND_MARGIN = 1e-5   # of the wrench scale: covers the joggle, and qhull on the pairs the kernel hands back


@numba.njit(parallel=True, cache=True, nogil=True)
def _support_bounds(points, normals, in_contact, centroids, radii, mu, edges, directions):
    P = in_contact.shape[0]
    out = np.full(P, np.inf)
    for g in numba.prange(P):
        W = _grasp_wrenches(points[g], normals[g], in_contact[g], centroids[g], radii[g], mu, edges)
        if W.shape[0] == 0:   # fewer than two contacts: no force closure
            out[g] = 0.0
            continue
        scale = 0.0
        for i in range(W.shape[0]):
            for j in range(6):
                scale = max(scale, abs(W[i, j]))
        for d in range(directions.shape[1]):
            if _dot(directions[g, d], directions[g, d]) < 0.5:   # no such facet
                continue
            support = -np.inf
            for i in range(W.shape[0]):
                support = max(support, _rowvec(W, i, directions[g, d]))
            out[g] = min(out[g], support)
        if out[g] < np.inf:
            out[g] = max(out[g], 0.0) + BOUND_MARGIN * scale
    return out


def support_bounds(points: np.ndarray, normals: np.ndarray, in_contact: np.ndarray, centroids: np.ndarray,
                   radii: np.ndarray, mu: float, edges: int, directions: np.ndarray) -> np.ndarray:
    """An upper bound on each grasp's epsilon without its hull (inputs as ``epsilon_batch``, plus
    unit directions P x D x 6): the ball of radius epsilon lies inside the wrench space, so
    epsilon is at most the space's support max_i u.w_i in any unit direction u; the least over the
    directions given (infinite where none is; 0 with fewer than two contacts), plus
    ``BOUND_MARGIN``. The directions of a similar grasp's nearest facets make it tight."""
    directions = np.ascontiguousarray(directions, dtype=np.float64)
    if directions.ndim != 3 or directions.shape[0] != len(in_contact) or directions.shape[2] != 6:
        raise ValueError(f"directions must be {len(in_contact)} x D x 6 (one set per grasp), got {directions.shape}")
    return _support_bounds(points, normals, in_contact, centroids, radii, float(mu), int(edges), directions)
