"""The inner loops of hand closure, compiled (numba): sphere tracing on distance grids.

Each (candidate, shape) pair moves on its own, so the loops run per pair,
spread over the cores, and stop as soon as that pair is done; vectorised
tensor code has to carry every pair through every step instead. Distances are
trilinear in the voxel-centre grid, clamped at its border, with the distance
to the grid's box as a lower bound outside it: exactly what
``SignedDistanceBatch`` computes with ``grid_sample``.
"""

from __future__ import annotations

import numba
import numpy as np

# How fast the queried distance can change per metre moved: trilinear interpolation of a
# 1-Lipschitz sampled distance is at most sqrt(3)-Lipschitz, and outside the grid the lower
# bound "border value less the way to the border" adds 1.
LIPSCHITZ = 1.0 + np.sqrt(3.0)
# How fast a cached distance is taken to fall when deciding which spheres (and clusters) to look
# up again: inside the grid the trilinear interpolant is at most sqrt(3)-Lipschitz. Outside it the
# lower bound can fall faster (LIPSCHITZ), but a point outside the grid is a margin away from every
# shape, where steps are a voxel short of the distance anyway.
PRUNE_RATE = float(np.sqrt(3.0))


@numba.njit(cache=True, inline="always")
def grid_distance(grid, floor, origin, R, h, x, y, z):
    """Signed distance at world point (x, y, z) on one grid (n x n x n, voxel centres); outside the
    grid a lower bound (``floor``: the smallest distance on the grid's border, at least 0)."""
    i0, j0, k0, fi, fj, fk, outside2 = _cell(grid.shape[0], origin, R, h, x, y, z)
    inner = _trilinear(grid, i0, j0, k0, fi, fj, fk)
    if outside2 > 0.0:
        # Two lower bounds: the way back to the grid plus the least distance on its border
        # (``floor``: any path to the shape crosses the border), and the nearest border value
        # less the way out. The first keeps a sphere centred just outside from ever "touching".
        out = np.sqrt(outside2) * h
        return max(out + floor, inner - out)
    return inner


@numba.njit(cache=True, inline="always")
def _axis(dx, dy, dz, R, k, h, n):
    """Voxel-centre coordinate along grid axis k, clamped to the grid, and how far outside it was."""
    c = (dx * R[0, k] + dy * R[1, k] + dz * R[2, k]) / h - 0.5
    cc = min(max(c, 0.0), n - 1.0)
    i = min(int(cc), n - 2)
    return i, cc - i, (c - cc) ** 2


@numba.njit(cache=True, inline="always")
def _cell(n, origin, R, h, x, y, z):
    """The grid cell holding a world point (clamped to the grid) and the squared way out to it, in voxels."""
    dx, dy, dz = x - origin[0], y - origin[1], z - origin[2]
    i0, fi, oi = _axis(dx, dy, dz, R, 0, h, n)
    j0, fj, oj = _axis(dx, dy, dz, R, 1, h, n)
    k0, fk, ok = _axis(dx, dy, dz, R, 2, h, n)
    return i0, j0, k0, fi, fj, fk, oi + oj + ok


@numba.njit(cache=True, inline="always")
def _trilinear(grid, i0, j0, k0, fi, fj, fk):
    c00 = grid[i0, j0, k0] * (1 - fk) + grid[i0, j0, k0 + 1] * fk
    c01 = grid[i0, j0 + 1, k0] * (1 - fk) + grid[i0, j0 + 1, k0 + 1] * fk
    c10 = grid[i0 + 1, j0, k0] * (1 - fk) + grid[i0 + 1, j0, k0 + 1] * fk
    c11 = grid[i0 + 1, j0 + 1, k0] * (1 - fk) + grid[i0 + 1, j0 + 1, k0 + 1] * fk
    return (c00 * (1 - fj) + c01 * fj) * (1 - fi) + (c10 * (1 - fj) + c11 * fj) * fi


@numba.njit(cache=True, inline="always")
def _point_distance(grid, floor, origin, R, h, X, px, py, pz):
    """Distance of a point given in the frame of pose X (4 x 4, world from that frame)."""
    x = X[0, 0] * px + X[0, 1] * py + X[0, 2] * pz + X[0, 3]
    y = X[1, 0] * px + X[1, 1] * py + X[1, 2] * pz + X[1, 3]
    z = X[2, 0] * px + X[2, 1] * py + X[2, 2] * pz + X[2, 3]
    return grid_distance(grid, floor, origin, R, h, x, y, z)


@numba.njit(parallel=True, cache=True, nogil=True)
def approach(points, radius, starts, offset, centres, reach, X_start, t_start, volume, floors, origin, R, h, margin, tol, max_travel,
             iterations):
    """Travel along each pose's +z until the first touch, for every (candidate, shape) pair.

    points: C x M x 3 sphere centres in the pose frame (radii M), grouped in clusters
    ``starts[g]:starts[g + 1]``, each member ``offset`` (M) from its cluster's centre (a member
    never looked up is bounded from the centre's distance); centres: C x G x 3 the clusters'
    centres and reach: G, how far
    beyond its centre any member's surface lies (a cluster whose centre is farther than that
    from the shape than the best distance so far cannot hold the closest sphere and is not
    opened). X_start: C x 4 x 4; t_start: C x S, travel already known to be free (e.g. on the
    union of the shapes); volume: S x channels x n x n x n (channel 0 the distance) on one grid
    frame. Returns travel and touched, C x S."""
    C, M, G = points.shape[0], points.shape[1], centres.shape[1]
    S = volume.shape[0]
    travel = np.zeros((C, S))
    touched = np.zeros((C, S), np.bool_)
    for pair in numba.prange(C * S):
        s, c = pair // C, pair % C  # shape-major: one shape's grid stays in cache
        grid, floor = volume[s, 0], floors[s]
        X = X_start[c].copy()
        # A point's last distance less PRUNE_RATE x the travel since bounds its distance now;
        # only points (and clusters) whose bound is under the best exact distance are looked up.
        # Bounds are kept as (distance + PRUNE_RATE x travel when looked up): less PRUNE_RATE x the
        # travel now, a lower bound on the distance now, with nothing to update per step.
        key = np.full(M, -np.inf)
        gkey = np.full(G, -np.inf)
        t, last = t_start[c, s], 0
        if t >= max_travel:
            travel[c, s] = t
            continue
        for _ in range(iterations):
            for k in range(3):
                X[k, 3] = X_start[c, k, 3] + t * X_start[c, k, 2]
            now = PRUNE_RATE * t
            dmin, first = np.inf, last
            for q in range(G):
                g = (first + q) % G  # last step's closest cluster first
                if gkey[g] - now - reach[g] >= dmin:
                    continue
                dg = _point_distance(grid, floor, origin, R, h, X, centres[c, g, 0], centres[c, g, 1], centres[c, g, 2])
                gkey[g] = dg + now
                if dg - reach[g] >= dmin:
                    continue
                for m in range(starts[g], starts[g + 1]):
                    key[m] = max(key[m], gkey[g] - PRUNE_RATE * offset[m])
                    if key[m] - now - radius[m] >= dmin:
                        continue
                    d = _point_distance(grid, floor, origin, R, h, X, points[c, m, 0], points[c, m, 1], points[c, m, 2])
                    key[m] = d + now
                    if d - radius[m] < dmin:
                        dmin, last = d - radius[m], g
            if dmin <= tol:
                touched[c, s] = True
                break
            # A little less than the distance: far from the surface the grid is only good to a voxel.
            # Far off, the distance less half a voxel (the grid is good to a voxel there); near
            # the surface a share of it the interpolated distance cannot lose faster than.
            t += max(dmin - margin, dmin / LIPSCHITZ, tol / 2)
            if t >= max_travel:
                break
        travel[c, s] = t
    return travel, touched


@numba.njit(cache=True, inline="always")
def _link_distance(grid, floor, origin, R, h, X, u, z, n, angle, base, along, across, radii, bound):
    """Smallest sphere distance of a link: spheres at base + s (cos a u + sin a z) + w n, palm frame
    (s along the link, w across it on the joint axis n, which flexion leaves in place).

    ``bound`` holds a lower bound of each sphere's distance (kept up to date by the
    caller as the link moves); spheres that cannot be the closest are not looked up."""
    ca, sa = np.cos(angle), np.sin(angle)
    dx, dy, dz = ca * u[0] + sa * z[0], ca * u[1] + sa * z[1], ca * u[2] + sa * z[2]
    K = along.shape[0]
    first = 0
    for k in range(1, K):
        if bound[k] < bound[first]:
            first = k
    dmin = np.inf
    for q in range(K):
        k = (first + q) % K
        if bound[k] - radii[k] >= dmin:
            continue
        s, w = along[k], across[k]
        bound[k] = _point_distance(grid, floor, origin, R, h, X, base[0] + s * dx + w * n[0], base[1] + s * dy + w * n[1],
                                   base[2] + s * dz + w * n[2])
        dmin = min(dmin, bound[k] - radii[k])
    return dmin


@numba.njit(cache=True, inline="always")
def _flex(grid, floor, origin, R, h, X, J, u, z, n, prox_len, s1, w1, r1, s2, w2, r2, theta, phi, prox_max, ratio, offset,
          margin, tol, iterations, knuckle, b1, b2):
    """Coupled flexion of one finger from (theta, phi) until a link's spheres come within ``tol``
    or the proximal joint reaches its limit. ``b1``/``b2`` hold lower bounds of the spheres' centre
    distances at the start (-inf: unknown), kept valid as the finger moves. Returns (theta, phi,
    proximal hit, distal hit)."""
    reach_prox = max(np.max(np.abs(s1)), 1e-3)
    reach_all = prox_len + np.max(np.abs(s2))
    for _ in range(iterations):
        ct, st = np.cos(theta), np.sin(theta)
        for k in range(3):
            knuckle[k] = J[k] + prox_len * (ct * u[k] + st * z[k])
        d1 = _link_distance(grid, floor, origin, R, h, X, u, z, n, theta, J, s1, w1, r1, b1)
        d2 = _link_distance(grid, floor, origin, R, h, X, u, z, n, theta + phi, knuckle, s2, w2, r2, b2)
        hit1, hit2 = d1 <= tol, d2 <= tol
        if hit1 or hit2:
            return theta, phi, hit1, hit2
        # Far off, the distance less half a voxel; near the surface a share of it that the
        # interpolated distance cannot lose faster than (it is at most sqrt(3)-Lipschitz).
        step = max(min(max(d1 - margin, d1 / LIPSCHITZ) / reach_prox,
                       max(d2 - margin, d2 / LIPSCHITZ) / (reach_all * (1 + ratio))), 2e-4)
        new_theta = min(theta + step, prox_max)
        moved = new_theta - theta
        # How far each sphere can have moved: an arc of its radius from the joint(s).
        for k in range(s1.shape[0]):
            b1[k] -= PRUNE_RATE * abs(s1[k]) * moved
        for k in range(s2.shape[0]):
            b2[k] -= PRUNE_RATE * (prox_len + abs(s2[k]) * (1 + ratio)) * moved
        theta = new_theta
        phi = ratio * theta + offset
        if theta >= prox_max:
            break
    return theta, phi, False, False


@numba.njit(parallel=True, cache=True, nogil=True)
def close_fingers(X_WP, touched, joints, radials, ups, normals, prox_len, prox_s, prox_w, prox_r, dist_s, dist_w,
                  dist_r, coarse_prox_s, coarse_prox_r, coarse_prox_of, coarse_prox_off, coarse_dist_s, coarse_dist_r,
                  coarse_dist_of, coarse_dist_off, prox_max, dist_max, ratio, offset, volume, floors, origin, R, h,
                  margin, tol, iterations):
    """Flex every finger of every reached pair: coupled until a link touches, then breakaway.

    X_WP: C x S x 4 x 4 palm poses after the approach; per finger f (leading axis 3):
    joints/radials/ups/normals C x 3 (palm frame: proximal joint, link direction at zero
    flexion, the direction flexion lifts it to, the joint axis), link lengths, each link's
    spheres (coordinates along and across it, radii) and a few coarse spheres on its centre
    line enclosing them (the finger flexes on those first, then on the fine ones from where
    they touch), joint limits. Returns proximal and distal angles, C x S x 3."""
    C, S = touched.shape
    K1, K2 = prox_s.shape[1], dist_s.shape[1]
    Q1, Q2 = coarse_prox_s.shape[1], coarse_dist_s.shape[1]
    theta_out = np.zeros((C, S, 3))
    phi_out = np.full((C, S, 3), offset)
    zero1, zero2 = np.zeros(Q1), np.zeros(Q2)
    for pair in numba.prange(C * S):
        s, c = pair // C, pair % C  # shape-major: one shape's grid stays in cache
        if not touched[c, s]:
            continue
        grid, floor = volume[s, 0], floors[s]
        X = X_WP[c, s]
        knuckle = np.empty(3)
        b1, b2 = np.empty(K1), np.empty(K2)
        c1, c2 = np.empty(Q1), np.empty(Q2)
        for f in range(3):
            J, u, z, n = joints[f, c], radials[f, c], ups[f, c], normals[f, c]
            # Coarse first: its spheres enclose the fine ones, so where they touch the fine ones do not yet.
            c1[:], c2[:] = -np.inf, -np.inf
            theta, phi, _, _ = _flex(grid, floor, origin, R, h, X, J, u, z, n, prox_len[f], coarse_prox_s[f], zero1,
                                     coarse_prox_r[f], coarse_dist_s[f], zero2, coarse_dist_r[f], 0.0, offset,
                                     prox_max[f], ratio, offset, margin, tol, iterations, knuckle, c1, c2)
            # The fine spheres start bounded by their coarse sphere's distance less their offset in it.
            for k in range(K1):
                b1[k] = c1[coarse_prox_of[f, k]] - PRUNE_RATE * coarse_prox_off[f, k]
            for k in range(K2):
                b2[k] = c2[coarse_dist_of[f, k]] - PRUNE_RATE * coarse_dist_off[f, k]
            theta, phi, hit1, hit2 = _flex(grid, floor, origin, R, h, X, J, u, z, n, prox_len[f], prox_s[f], prox_w[f],
                                           prox_r[f], dist_s[f], dist_w[f], dist_r[f], theta, phi, prox_max[f],
                                           ratio, offset, margin, tol, iterations, knuckle, b1, b2)
            if hit1 and not hit2:  # breakaway: the distal link closes on alone
                ct, st = np.cos(theta), np.sin(theta)
                for k in range(3):
                    knuckle[k] = J[k] + prox_len[f] * (ct * u[k] + st * z[k])
                reach_dist = np.max(np.abs(dist_s[f]))
                for _ in range(iterations):
                    d2 = _link_distance(grid, floor, origin, R, h, X, u, z, n, theta + phi, knuckle, dist_s[f], dist_w[f],
                                        dist_r[f], b2)
                    if d2 <= tol:
                        break
                    new_phi = min(phi + max(max(d2 - margin, d2 / LIPSCHITZ) / reach_dist, 2e-4), dist_max[f])
                    for k in range(K2):
                        b2[k] -= PRUNE_RATE * abs(dist_s[f, k]) * (new_phi - phi)
                    phi = new_phi
                    if phi >= dist_max[f]:
                        break
            theta_out[c, s, f], phi_out[c, s, f] = theta, phi
    return theta_out, phi_out


@numba.njit(cache=True, inline="always")
def _voxel_gradient(grid, axis, i, j, k, h1, h2):
    """The distance's central difference along grid ``axis`` at voxel (i, j, k), one-sided at the
    grid's faces: exactly ``np.gradient(grid, h)`` (float32, as the grid; h1 = float32(h),
    h2 = float32(2 h)), computed where it is needed instead of kept as three more grids."""
    if axis == 0:
        lo, hi = max(i - 1, 0), min(i + 1, grid.shape[0] - 1)
        d = grid[hi, j, k] - grid[lo, j, k]
    elif axis == 1:
        lo, hi = max(j - 1, 0), min(j + 1, grid.shape[1] - 1)
        d = grid[i, hi, k] - grid[i, lo, k]
    else:
        lo, hi = max(k - 1, 0), min(k + 1, grid.shape[2] - 1)
        d = grid[i, j, hi] - grid[i, j, lo]
    return d / h2 if hi - lo == 2 else d / h1


@numba.njit(cache=True, inline="always")
def _trilinear_gradient(grid, axis, i0, j0, k0, fi, fj, fk, h1, h2):
    """``_trilinear`` of the voxels' central differences along ``axis``."""
    c00 = (_voxel_gradient(grid, axis, i0, j0, k0, h1, h2) * (1 - fk)
           + _voxel_gradient(grid, axis, i0, j0, k0 + 1, h1, h2) * fk)
    c01 = (_voxel_gradient(grid, axis, i0, j0 + 1, k0, h1, h2) * (1 - fk)
           + _voxel_gradient(grid, axis, i0, j0 + 1, k0 + 1, h1, h2) * fk)
    c10 = (_voxel_gradient(grid, axis, i0 + 1, j0, k0, h1, h2) * (1 - fk)
           + _voxel_gradient(grid, axis, i0 + 1, j0, k0 + 1, h1, h2) * fk)
    c11 = (_voxel_gradient(grid, axis, i0 + 1, j0 + 1, k0, h1, h2) * (1 - fk)
           + _voxel_gradient(grid, axis, i0 + 1, j0 + 1, k0 + 1, h1, h2) * fk)
    return (c00 * (1 - fj) + c01 * fj) * (1 - fi) + (c10 * (1 - fj) + c11 * fj) * fi


@numba.njit(cache=True, inline="always")
def _grid_normal(grid, origin, R, h, x, y, z):
    """Unit outward normal (world) at a world point: the interpolated distance gradient."""
    i0, j0, k0, fi, fj, fk, _ = _cell(grid.shape[0], origin, R, h, x, y, z)
    h1, h2 = np.float32(h), np.float32(2.0 * h)
    g0 = _trilinear_gradient(grid, 0, i0, j0, k0, fi, fj, fk, h1, h2)
    g1 = _trilinear_gradient(grid, 1, i0, j0, k0, fi, fj, fk, h1, h2)
    g2 = _trilinear_gradient(grid, 2, i0, j0, k0, fi, fj, fk, h1, h2)
    nx = R[0, 0] * g0 + R[0, 1] * g1 + R[0, 2] * g2
    ny = R[1, 0] * g0 + R[1, 1] * g1 + R[1, 2] * g2
    nz = R[2, 0] * g0 + R[2, 1] * g1 + R[2, 2] * g2
    norm = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-9)
    return nx / norm, ny / norm, nz / norm


@numba.njit(cache=True, inline="always")
def _patch(dist, a, b, tol, slots):
    """Up to four spheres of a link's patch: the touching ones (distance <= tol) at the extremes of
    the surface coordinates a and b (deduplicated, in ``slots``, -1 for unused); with none touching,
    the closest sphere alone. Returns whether any touched."""
    slots[:] = -1
    best = 0
    for k in range(dist.shape[0]):
        if dist[k] < dist[best]:
            best = k
    if dist[best] > tol:
        slots[0] = best
        return False
    lo_a, hi_a, lo_b, hi_b = best, best, best, best
    for k in range(dist.shape[0]):
        if dist[k] <= tol:
            if a[k] < a[lo_a]:
                lo_a = k
            if a[k] > a[hi_a]:
                hi_a = k
            if b[k] < b[lo_b]:
                lo_b = k
            if b[k] > b[hi_b]:
                hi_b = k
    m = 0
    for k in (lo_a, hi_a, lo_b, hi_b):
        seen = False
        for q in range(m):
            if slots[q] == k:
                seen = True
        if not seen:
            slots[m] = k
            m += 1
    return True


@numba.njit(parallel=True, cache=True, nogil=True)
def link_contacts(X_WP, touched, theta, phi, palm, palm_r, palm_starts, palm_centres, palm_reach, joints, radials, ups,
                  normals, prox_len, prox_s, prox_w, dist_s, dist_w, prox_r, dist_r, coarse_prox_s, coarse_prox_r,
                  coarse_prox_of, coarse_dist_s, coarse_dist_r, coarse_dist_of, volume, floors, origin, R, h, tol, patch):
    """Per pair and link (palm, then proximal and distal of each finger), ``patch`` contact slots:
    the surface points and outward normals (world) of the extreme touching spheres of the link
    (``_patch``), and whether each slot touches (the sphere within ``tol`` of the surface).

    palm: C x M x 3 sphere centres rigid with the palm (palm frame, radii ``palm_r``) in clusters
    (as ``approach`` takes them): a cluster that cannot come within ``tol`` is not opened."""
    C, S = touched.shape
    L = 7 * patch
    points = np.full((C, S, L, 3), np.nan)
    out_normals = np.full((C, S, L, 3), np.nan)
    contact = np.zeros((C, S, L), np.bool_)
    Mp, K1, K2 = palm.shape[1], prox_s.shape[1], dist_s.shape[1]
    for pair in numba.prange(C * S):
        s, c = pair // C, pair % C  # shape-major: one shape's grid stays in cache
        vol, floor = volume[s], floors[s]
        X = X_WP[c, s]
        centres = np.empty((max(Mp, K1, K2), 3))
        dist = np.empty(max(Mp, K1, K2))
        a = np.empty(max(Mp, K1, K2))
        b = np.empty(max(Mp, K1, K2))
        rad = np.empty(max(Mp, K1, K2))
        slots = np.empty(4, np.int64)
        knuckle = np.empty(3)
        near = np.zeros(max(coarse_prox_s.shape[1], coarse_dist_s.shape[1]), np.bool_)
        for link in range(7):
            if link == 0:
                K = Mp
                for m in range(Mp):
                    rad[m] = palm_r[m]
                    for k in range(3):
                        centres[m, k] = palm[c, m, k]
                    a[m], b[m] = palm[c, m, 0], palm[c, m, 1]
                    dist[m] = np.inf
                for g in range(palm_centres.shape[1]):
                    d = _point_distance(vol[0], floor, origin, R, h, X, palm_centres[c, g, 0], palm_centres[c, g, 1],
                                        palm_centres[c, g, 2])
                    if d - palm_reach[g] > tol:
                        continue
                    for m in range(palm_starts[g], palm_starts[g + 1]):
                        dist[m] = _point_distance(vol[0], floor, origin, R, h, X, centres[m, 0], centres[m, 1],
                                                  centres[m, 2]) - rad[m]
            else:
                f, distal = (link - 1) // 2, (link - 1) % 2
                J, u, z, nn = joints[f, c], radials[f, c], ups[f, c], normals[f, c]
                ct, st = np.cos(theta[c, s, f]), np.sin(theta[c, s, f])
                if distal == 0:
                    K, r, along, across = K1, prox_r[f], prox_s[f], prox_w[f]
                    cs, cr, cof = coarse_prox_s[f], coarse_prox_r[f], coarse_prox_of[f]
                    ang, base = theta[c, s, f], J
                else:
                    for k in range(3):
                        knuckle[k] = J[k] + prox_len[f] * (ct * u[k] + st * z[k])
                    K, r, along, across = K2, dist_r[f], dist_s[f], dist_w[f]
                    cs, cr, cof = coarse_dist_s[f], coarse_dist_r[f], coarse_dist_of[f]
                    ang, base = theta[c, s, f] + phi[c, s, f], knuckle
                ca, sa = np.cos(ang), np.sin(ang)
                dx, dy, dz = ca * u[0] + sa * z[0], ca * u[1] + sa * z[1], ca * u[2] + sa * z[2]
                for g in range(cs.shape[0]):  # enclosing spheres farther than tol: their members are too
                    near[g] = _point_distance(vol[0], floor, origin, R, h, X, base[0] + cs[g] * dx, base[1] + cs[g] * dy,
                                              base[2] + cs[g] * dz) - cr[g] <= tol
                for m in range(K):
                    for k in range(3):
                        centres[m, k] = base[k] + along[m] * (ca * u[k] + sa * z[k]) + across[m] * nn[k]
                    a[m], b[m], rad[m] = along[m], across[m], r
                    if near[cof[m]]:
                        dist[m] = _point_distance(vol[0], floor, origin, R, h, X, centres[m, 0], centres[m, 1],
                                                  centres[m, 2]) - r
                    else:
                        dist[m] = np.inf
            any_touch = _patch(dist[:K], a[:K], b[:K], tol, slots)
            for q in range(min(patch, 4)):
                m = slots[q]
                if m < 0 or not np.isfinite(dist[m]):
                    break
                px, py, pz = centres[m, 0], centres[m, 1], centres[m, 2]
                wx = X[0, 0] * px + X[0, 1] * py + X[0, 2] * pz + X[0, 3]
                wy = X[1, 0] * px + X[1, 1] * py + X[1, 2] * pz + X[1, 3]
                wz = X[2, 0] * px + X[2, 1] * py + X[2, 2] * pz + X[2, 3]
                # From the sphere's centre to its surface point facing the shape, then onto the
                # shape's surface from there, where the distance grid is most accurate.
                nx, ny, nz = _grid_normal(vol[0], origin, R, h, wx, wy, wz)
                wx, wy, wz = wx - rad[m] * nx, wy - rad[m] * ny, wz - rad[m] * nz
                nx, ny, nz = _grid_normal(vol[0], origin, R, h, wx, wy, wz)
                back = grid_distance(vol[0], floor, origin, R, h, wx, wy, wz)
                slot = link * patch + q
                points[c, s, slot, 0] = wx - back * nx
                points[c, s, slot, 1] = wy - back * ny
                points[c, s, slot, 2] = wz - back * nz
                out_normals[c, s, slot, 0], out_normals[c, s, slot, 1], out_normals[c, s, slot, 2] = nx, ny, nz
                contact[c, s, slot] = touched[c, s] and any_touch
    return points, out_normals, contact
