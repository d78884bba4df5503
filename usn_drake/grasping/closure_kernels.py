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


@numba.njit(cache=True, inline="always")
def grid_distance(grid, origin, R, h, x, y, z):
    """Signed distance at world point (x, y, z) on one grid (n x n x n, voxel centres)."""
    i0, j0, k0, fi, fj, fk, outside2 = _cell(grid.shape[0], origin, R, h, x, y, z)
    inner = _trilinear(grid, i0, j0, k0, fi, fj, fk)
    if outside2 > 0.0:
        out = np.sqrt(outside2) * h
        return max(out, inner - out)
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
def _point_distance(grid, origin, R, h, X, px, py, pz):
    """Distance of a point given in the frame of pose X (4 x 4, world from that frame)."""
    x = X[0, 0] * px + X[0, 1] * py + X[0, 2] * pz + X[0, 3]
    y = X[1, 0] * px + X[1, 1] * py + X[1, 2] * pz + X[1, 3]
    z = X[2, 0] * px + X[2, 1] * py + X[2, 2] * pz + X[2, 3]
    return grid_distance(grid, origin, R, h, x, y, z)


@numba.njit(parallel=True, cache=True)
def approach(points, radius, X_start, t_start, volume, origin, R, h, margin, tol, max_travel, iterations):
    """Travel along each pose's +z until the first touch, for every (candidate, shape) pair.

    points: C x M x 3 in the pose frame (sphere centres, radii M); X_start: C x 4 x 4;
    t_start: C, travel already known to be free (e.g. on the union of the shapes);
    volume: S x channels x n x n x n (channel 0 the distance) on one grid frame.
    Returns travel and touched, C x S."""
    C, M = points.shape[0], points.shape[1]
    S = volume.shape[0]
    travel = np.zeros((C, S))
    touched = np.zeros((C, S), np.bool_)
    for pair in numba.prange(C * S):
        c, s = pair // S, pair % S
        grid = volume[s, 0]
        X = X_start[c].copy()
        # A point's last distance less LIPSCHITZ x the travel since is a lower bound on its
        # distance now; only points whose bound is under the best exact distance are looked up.
        bound = np.full(M, -np.inf)
        t, step, last = t_start[c], 0.0, 0
        if t >= max_travel:
            travel[c, s] = t
            continue
        for _ in range(iterations):
            for k in range(3):
                X[k, 3] = X_start[c, k, 3] + t * X_start[c, k, 2]
            for m in range(M):
                bound[m] -= LIPSCHITZ * step
            dmin, first = np.inf, last
            for q in range(M):
                m = (first + q) % M  # last step's closest point first
                if bound[m] - radius[m] >= dmin:
                    continue
                bound[m] = _point_distance(grid, origin, R, h, X, points[c, m, 0], points[c, m, 1], points[c, m, 2])
                if bound[m] - radius[m] < dmin:
                    dmin, last = bound[m] - radius[m], m
            if dmin <= tol:
                touched[c, s] = True
                break
            # A little less than the distance: far from the surface the grid is only good to a voxel.
            step = max(dmin - margin, tol / 2)
            t += step
            if t >= max_travel:
                break
        travel[c, s] = t
    return travel, touched


@numba.njit(cache=True, inline="always")
def _link_distance(grid, origin, R, h, X, u, z, angle, base, s_along, radius, bound):
    """Smallest sphere distance of a link: spheres at base + s * (cos a u + sin a z), palm frame.

    ``bound`` holds a lower bound of each sphere's distance (kept up to date by the
    caller as the link moves); spheres that cannot be the closest are not looked up."""
    ca, sa = np.cos(angle), np.sin(angle)
    dx, dy, dz = ca * u[0] + sa * z[0], ca * u[1] + sa * z[1], ca * u[2] + sa * z[2]
    first = 0
    for k in range(1, s_along.shape[0]):
        if bound[k] < bound[first]:
            first = k
    dmin = np.inf
    for q in range(s_along.shape[0]):
        k = (first + q) % s_along.shape[0]
        if bound[k] - radius >= dmin:
            continue
        s = s_along[k]
        bound[k] = _point_distance(grid, origin, R, h, X, base[0] + s * dx, base[1] + s * dy, base[2] + s * dz)
        dmin = min(dmin, bound[k] - radius)
    return dmin


@numba.njit(parallel=True, cache=True)
def close_fingers(X_WP, touched, joints, radials, ups, prox_len, prox_s, dist_s, prox_r, dist_r, prox_max,
                  dist_max, ratio, offset, volume, origin, R, h, margin, tol, iterations):
    """Flex every finger of every reached pair: coupled until a link touches, then breakaway.

    X_WP: C x S x 4 x 4 palm poses after the approach; per finger f (leading axis 3):
    joints/radials/ups C x 3 (palm frame), link lengths, sphere positions and radii,
    joint limits. Returns proximal and distal angles, C x S x 3."""
    C, S = touched.shape
    K = prox_s.shape[1]
    theta_out = np.zeros((C, S, 3))
    phi_out = np.full((C, S, 3), offset)
    for pair in numba.prange(C * S):
        c, s = pair // S, pair % S
        if not touched[c, s]:
            continue
        grid = volume[s, 0]
        X = X_WP[c, s]
        knuckle = np.empty(3)
        b1, b2 = np.empty(K), np.empty(dist_s.shape[1])
        for f in range(3):
            J, u, z = joints[f, c], radials[f, c], ups[f, c]
            reach_prox = prox_s[f, -1]
            reach_all = prox_len[f] + dist_s[f, -1]
            theta, phi = 0.0, offset
            stalled = False
            b1[:], b2[:] = -np.inf, -np.inf
            for _ in range(iterations):
                ct, st = np.cos(theta), np.sin(theta)
                for k in range(3):
                    knuckle[k] = J[k] + prox_len[f] * (ct * u[k] + st * z[k])
                d1 = _link_distance(grid, origin, R, h, X, u, z, theta, J, prox_s[f], prox_r[f], b1)
                d2 = _link_distance(grid, origin, R, h, X, u, z, theta + phi, knuckle, dist_s[f], dist_r[f], b2)
                hit1, hit2 = d1 <= tol, d2 <= tol
                if hit1 or hit2:
                    stalled = hit1 and not hit2
                    break
                step = max(min((d1 - margin) / reach_prox, (d2 - margin) / (reach_all * (1 + ratio))), 2e-3)
                new_theta = min(theta + step, prox_max[f])
                moved = new_theta - theta
                # How far each sphere can have moved: an arc of its radius from the joint(s).
                for k in range(K):
                    b1[k] -= LIPSCHITZ * prox_s[f, k] * moved
                for k in range(dist_s.shape[1]):
                    b2[k] -= LIPSCHITZ * (prox_len[f] + dist_s[f, k] * (1 + ratio)) * moved
                theta = new_theta
                phi = ratio * theta + offset
                if theta >= prox_max[f]:
                    break
            if stalled:  # breakaway: the distal link closes on alone
                ct, st = np.cos(theta), np.sin(theta)
                for k in range(3):
                    knuckle[k] = J[k] + prox_len[f] * (ct * u[k] + st * z[k])
                for _ in range(iterations):
                    d2 = _link_distance(grid, origin, R, h, X, u, z, theta + phi, knuckle, dist_s[f], dist_r[f], b2)
                    if d2 <= tol:
                        break
                    new_phi = min(phi + max((d2 - margin) / dist_s[f, -1], 2e-3), dist_max[f])
                    for k in range(dist_s.shape[1]):
                        b2[k] -= LIPSCHITZ * dist_s[f, k] * (new_phi - phi)
                    phi = new_phi
                    if phi >= dist_max[f]:
                        break
            theta_out[c, s, f], phi_out[c, s, f] = theta, phi
    return theta_out, phi_out


@numba.njit(cache=True, inline="always")
def _closest_sphere(vol, origin, R, h, X, base, dx, dy, dz, s_along, radius, out):
    """Spheres at base + s * (dx, dy, dz) (pose-X frame): put the distance and world centre of
    any closer than ``out[0]`` into ``out``."""
    for k in range(s_along.shape[0]):
        s = s_along[k]
        px, py, pz = base[0] + s * dx, base[1] + s * dy, base[2] + s * dz
        d = _point_distance(vol[0], origin, R, h, X, px, py, pz) - radius
        if d < out[0]:
            out[0] = d
            out[1] = X[0, 0] * px + X[0, 1] * py + X[0, 2] * pz + X[0, 3]
            out[2] = X[1, 0] * px + X[1, 1] * py + X[1, 2] * pz + X[1, 3]
            out[3] = X[2, 0] * px + X[2, 1] * py + X[2, 2] * pz + X[2, 3]


@numba.njit(parallel=True, cache=True)
def link_contacts(X_WP, touched, theta, phi, palm, joints, radials, ups, prox_len, prox_s, dist_s, prox_r,
                  dist_r, volume, origin, R, h, tol):
    """Per pair and link (palm, then proximal and distal of each finger): the closest sphere's
    surface point, outward normal (world) and whether it touches (within 2 x tol)."""
    C, S = touched.shape
    points = np.full((C, S, 7, 3), np.nan)
    normals = np.full((C, S, 7, 3), np.nan)
    contact = np.zeros((C, S, 7), np.bool_)
    zero = np.zeros(1)
    for pair in numba.prange(C * S):
        c, s = pair // S, pair % S
        vol = volume[s]
        X = X_WP[c, s]
        n = vol.shape[1]
        best = np.empty(4)
        knuckle = np.empty(3)
        for link in range(7):
            best[0] = np.inf
            if link == 0:
                for m in range(palm.shape[0]):
                    _closest_sphere(vol, origin, R, h, X, palm[m], 1.0, 0.0, 0.0, zero, 0.0, best)
                r = 0.0
            else:
                f, distal = (link - 1) // 2, (link - 1) % 2
                J, u, z = joints[f, c], radials[f, c], ups[f, c]
                ct, st = np.cos(theta[c, s, f]), np.sin(theta[c, s, f])
                if distal == 0:
                    _closest_sphere(vol, origin, R, h, X, J, ct * u[0] + st * z[0], ct * u[1] + st * z[1],
                                    ct * u[2] + st * z[2], prox_s[f], prox_r[f], best)
                    r = prox_r[f]
                else:
                    for k in range(3):
                        knuckle[k] = J[k] + prox_len[f] * (ct * u[k] + st * z[k])
                    ca, sa = np.cos(theta[c, s, f] + phi[c, s, f]), np.sin(theta[c, s, f] + phi[c, s, f])
                    _closest_sphere(vol, origin, R, h, X, knuckle, ca * u[0] + sa * z[0], ca * u[1] + sa * z[1],
                                    ca * u[2] + sa * z[2], dist_s[f], dist_r[f], best)
                    r = dist_r[f]
            i0, j0, k0, fi, fj, fk, _ = _cell(n, origin, R, h, best[1], best[2], best[3])
            g0 = _trilinear(vol[1], i0, j0, k0, fi, fj, fk)
            g1 = _trilinear(vol[2], i0, j0, k0, fi, fj, fk)
            g2 = _trilinear(vol[3], i0, j0, k0, fi, fj, fk)
            nx, ny, nz = R[0, 0] * g0 + R[0, 1] * g1 + R[0, 2] * g2, R[1, 0] * g0 + R[1, 1] * g1 + R[1, 2] * g2, \
                R[2, 0] * g0 + R[2, 1] * g1 + R[2, 2] * g2
            norm = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-9)
            nx, ny, nz = nx / norm, ny / norm, nz / norm
            back = best[0] + r  # from the sphere centre down to the surface, against the normal
            points[c, s, link, 0] = best[1] - back * nx
            points[c, s, link, 1] = best[2] - back * ny
            points[c, s, link, 2] = best[3] - back * nz
            normals[c, s, link, 0], normals[c, s, link, 1], normals[c, s, link, 2] = nx, ny, nz
            contact[c, s, link] = touched[c, s] and best[0] <= 2 * tol
    return points, normals, contact
