"""Closing the Barrett hand on shapes, as GraspIt's auto-grasp did, for many pairs at once.

For every (candidate, shape) pair: the hand starts 20 cm back along the
approach with its spread set and fingers open; it moves along the approach
until any part (palm or a finger link) touches; then each finger closes until
its links touch. Breakaway: when the proximal link stalls, the distal link
keeps closing to contact or to its limit. A distal contact stops the finger.

Every contact surface of the model file's hand — palm face, thumb housing,
knuckles, the six finger links — is a dense set of spheres (``hand_spheres``:
a flat face sits at most 0.5 mm between them); a link touches within
``CONTACT_TOL`` (0.5 mm) and reports the corners of its touching region as up
to ``PATCH`` contact points. Motion uses sphere tracing on signed-distance
grids (steps never larger than the distance to the surface), so nothing passes
through thin parts; the approach travels first on coarse spheres enclosing
the fine ones. The per-pair loops are compiled (``closure_kernels``), each
pair stopping as soon as it is done.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from usn_drake.grasping import closure_kernels as kernels
from usn_drake.grasping.hand_model import FINGERS, BarrettHandModel, default_hand, finger_link_poses
from usn_drake.grasping.hand_spheres import cluster_spheres, finger_link_spheres, palm_spheres
from usn_drake.grasping.sdf import SignedDistanceBatch
from usn_drake.robots.barrett import DISTAL_COUPLING_OFFSET, DISTAL_COUPLING_RATIO

START_BACK = 0.20           # the hand starts this far back along the approach
FINGER_ITERATIONS = 48      # sphere-tracing steps per finger and phase
CONTACT_TOL = 0.0005        # a link touches when within 0.5 mm of the surface
PATCH = 4                   # contact points per touching link: the corners of its contact patch
LINKS = ("palm",) + tuple(f"f{f}_{part}" for f in FINGERS for part in ("proximal", "distal"))
CONTACT_LINK = np.repeat(np.arange(len(LINKS)), PATCH)   # the link of each contact slot


@dataclass
class FingerGeometry:
    """One finger at a given spread, in the palm frame: where its proximal joint is,
    the plane it closes in, and its link lengths and sphere layout."""

    joint: np.ndarray          # C x 3 proximal joint position
    radial: np.ndarray         # C x 3 unit: the link direction at zero flexion
    up: np.ndarray             # C x 3 unit: the direction flexion lifts towards
    normal: np.ndarray         # C x 3 unit: the joint axis (across the links; flexion leaves it in place)
    prox_len: float
    dist_len: float
    prox_s: np.ndarray         # sphere coordinates along the proximal link (m, from its joint)
    prox_w: np.ndarray         # ... and across it (along ``normal``)
    dist_s: np.ndarray
    dist_w: np.ndarray
    prox_r: float
    dist_r: float
    prox_max: float            # joint upper limits from the model file
    dist_max: float
    coarse_prox_s: np.ndarray  # a few spheres on each link's centre line enclosing its fine ones
    coarse_prox_r: np.ndarray
    coarse_prox_of: np.ndarray  # the coarse sphere holding each fine one
    coarse_prox_off: np.ndarray  # ... and the fine one's distance from its centre
    coarse_dist_s: np.ndarray
    coarse_dist_r: np.ndarray
    coarse_dist_of: np.ndarray
    coarse_dist_off: np.ndarray


def finger_geometry(hand: BarrettHandModel, finger: int, spread: np.ndarray) -> FingerGeometry:
    f = f"bh_finger{finger}"
    X = finger_link_poses(hand, finger, spread, np.zeros_like(spread), np.zeros_like(spread))
    prox = X[f"{f}_proximal"]
    prox_len = float(np.linalg.norm(hand.X_P0[f"{f}_distal"][:3, 3] - hand.X_P0[f"{f}_proximal"][:3, 3]))
    dist_len = float(np.linalg.norm(hand.X_P0[f"{f}_tip"][:3, 3] - hand.X_P0[f"{f}_distal"][:3, 3]))
    # Flexion turns about -y of the link: it lifts +x towards +z of the link frame; y stays put.
    radial, normal, up = prox[..., :3, 0], prox[..., :3, 1], prox[..., :3, 2]
    p, d = finger_link_spheres(f"{f}_proximal", hand), finger_link_spheres(f"{f}_distal", hand)
    return FingerGeometry(prox[..., :3, 3], radial, up, normal, prox_len, dist_len, p.along, p.across, d.along,
                          d.across, p.radius, d.radius, hand.joint_limits(f"{f}_proximal_joint")[1],
                          hand.joint_limits(f"{f}_distal_joint")[1], *p.coarse(), *d.coarse())


def finger_points(g: FingerGeometry, theta: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres (palm frame) of the proximal and distal links: (C, K, 3) each.

    theta: proximal flexion, phi: distal angle relative to the proximal link; shapes (C,)."""
    theta, phi = np.asarray(theta, float)[:, None], np.asarray(phi, float)[:, None]
    d1 = np.cos(theta) * g.radial + np.sin(theta) * g.up
    d2 = np.cos(theta + phi) * g.radial + np.sin(theta + phi) * g.up
    n = g.normal[:, None, :]
    prox = g.joint[:, None, :] + g.prox_s[:, None] * d1[:, None, :] + g.prox_w[:, None] * n
    knuckle = g.joint + g.prox_len * d1
    dist = knuckle[:, None, :] + g.dist_s[:, None] * d2[:, None, :] + g.dist_w[:, None] * n
    return prox, dist


def palm_points(hand: BarrettHandModel, spread: float = 0.0) -> np.ndarray:
    """The palm's contact spheres' centres (palm frame) at one spread: palm face, thumb housing,
    knuckles; each lies its radius (``palm_spheres().radii``) under the surface it covers."""
    return palm_spheres(hand).centres(hand, np.array([spread]))[0]


@dataclass
class ClosureResult:
    """Per (candidate, shape): the palm pose at contact, joint values and contacts.

    Contacts come in slots, ``PATCH`` per link in ``LINKS`` order (``CONTACT_LINK`` names each
    slot's link): the corners of each link's contact patch."""

    X_WP: np.ndarray           # C x S x 4 x 4
    joints: np.ndarray         # C x S x 7 (spread, prox1, dist1, prox2, dist2, prox3, dist3)
    touched: np.ndarray        # C x S: the approach reached the shape
    contact_points: np.ndarray  # C x S x 7*PATCH x 3 (NaN where none)
    contact_normals: np.ndarray  # C x S x 7*PATCH x 3, outward from the shape
    in_contact: np.ndarray     # C x S x 7*PATCH bool

    @property
    def link_touching(self) -> np.ndarray:
        """C x S x 7: which links touch (any of their slots)."""
        return self.in_contact.reshape(self.in_contact.shape[:2] + (len(LINKS), -1)).any(axis=-1)


def _grid_args(sdf: SignedDistanceBatch) -> tuple:
    """The shapes' distance volume (S x 1 x n^3, shared memory, no copy), each shape's least distance on the
    grid's border (>= 0: the kernels' lower bound outside the grid) and the grid frame."""
    f = sdf.frame
    volume = sdf.volume.numpy()
    d = volume[:, 0]
    border = np.minimum.reduce([d[:, [0, -1]].min(axis=(1, 2, 3)), d[:, :, [0, -1]].min(axis=(1, 2, 3)),
                                d[:, :, :, [0, -1]].min(axis=(1, 2, 3))])
    floors = np.maximum(border, 0.0).astype(float)
    return volume, floors, np.asarray(f.origin_W, float), np.asarray(f.R_WG, float), float(f.voxel_size)


@dataclass
class _HandSetup:
    """Everything of a closure that depends only on the hand and the candidates' spreads (palm
    frame): the open hand's spheres and their clusters, the fingers' geometry, the palm's contact
    spheres and their clusters. The same candidates are closed on the mean and on the samples."""

    hand: BarrettHandModel
    geoms: dict
    open_points: np.ndarray
    open_radii: np.ndarray
    open_groups: object
    fingers: dict
    palm: np.ndarray
    palm_radii: np.ndarray
    palm_groups: object


_SETUPS: dict = {}       # (id(hand), spreads) -> _HandSetup, the last two
_SETUP_CACHE_SIZE = 2


def _hand_setup(hand: BarrettHandModel, spread: np.ndarray) -> _HandSetup:
    """The set-up for these candidates' spreads, from the cache when the same spreads were closed
    last (the mean, then the samples)."""
    key = (id(hand), spread.shape, spread.tobytes())
    hit = _SETUPS.get(key)
    if hit is not None and hit.hand is hand:
        return hit
    # Candidates share a few spreads (the uniform grid has 3 for 600): the geometry is built once
    # per spread, in order of first use (so the sphere clusters, taken on the first candidate's
    # spheres, are the same), and then given to every candidate.
    _, first, inverse = np.unique(spread, return_index=True, return_inverse=True)
    by_use = np.argsort(first)
    row = np.empty(len(first), np.int64)
    row[by_use] = np.arange(len(first))
    setup = _setup_rows(_build_setup(hand, spread[first[by_use]]), row[inverse.reshape(-1)])
    while len(_SETUPS) >= _SETUP_CACHE_SIZE:
        _SETUPS.pop(next(iter(_SETUPS)))
    _SETUPS[key] = setup
    return setup


def _build_setup(hand: BarrettHandModel, spread: np.ndarray) -> _HandSetup:
    """The set-up built candidate by candidate (``_hand_setup`` calls it once per distinct spread)."""
    C = len(spread)
    geoms = {f: finger_geometry(hand, f, spread) for f in FINGERS}
    # The approach moves every contact sphere of the open hand: palm, knuckles, housing, links.
    palm_set = palm_spheres(hand)
    palm = palm_set.centres(hand, spread)
    pts, radii, parts = [palm], [palm_set.radii], [palm_set.parts]
    for f in FINGERS:
        p1, p2 = finger_points(geoms[f], np.zeros(C), np.full(C, DISTAL_COUPLING_OFFSET))
        pts += [p1, p2]
        radii += [np.full(p1.shape[-2], geoms[f].prox_r), np.full(p2.shape[-2], geoms[f].dist_r)]
        parts += [np.full(p1.shape[-2], 10 + 2 * f), np.full(p2.shape[-2], 11 + 2 * f)]
    pts, radii, parts = np.concatenate(pts, axis=1), np.concatenate(radii), np.concatenate(parts)
    open_groups = cluster_spheres(pts, np.broadcast_to(radii, pts.shape[1:2]), parts) if C else None
    # Each link's contact patch: the palm's spheres in clusters too.
    groups = cluster_spheres(palm, palm_set.radii, palm_set.parts)
    return _HandSetup(hand, geoms, pts, radii, open_groups, _finger_arrays(geoms),
                      np.ascontiguousarray(palm[:, groups.order]), np.ascontiguousarray(palm_set.radii[groups.order]),
                      groups)


# The finger arrays with a candidate axis: axis 0 of a FingerGeometry's, axis 1 of ``_finger_arrays``' stacks.
_PER_FINGER_CANDIDATE = ("joint", "radial", "up", "normal")


def _setup_rows(setup: _HandSetup, rows: np.ndarray) -> _HandSetup:
    """``setup``'s candidates ``rows``, in that order (the same candidate may come more than once)."""
    def groups(g):
        return None if g is None else replace(g, centres=np.ascontiguousarray(g.centres[rows]))

    geoms = {f: replace(g, **{name: getattr(g, name)[rows] for name in _PER_FINGER_CANDIDATE})
             for f, g in setup.geoms.items()}
    fingers = {name: (np.ascontiguousarray(a[:, rows]) if name in _PER_FINGER_CANDIDATE else a)
               for name, a in setup.fingers.items()}
    return _HandSetup(setup.hand, geoms, np.ascontiguousarray(setup.open_points[rows]), setup.open_radii,
                      groups(setup.open_groups), fingers, np.ascontiguousarray(setup.palm[rows]), setup.palm_radii,
                      groups(setup.palm_groups))


def close_hand(X_WP_aim: np.ndarray, spread: np.ndarray, sdf: SignedDistanceBatch,
               shape_ids: np.ndarray | None = None, hand: BarrettHandModel | None = None,
               max_travel: float = 0.6, iterations: int = 64, stop_travel: np.ndarray | None = None,
               palm_travel: np.ndarray | None = None, only: np.ndarray | None = None) -> ClosureResult:
    """Close the hand for C candidates on S shapes.

    ``stop_travel`` (C, NaN: none) stops a candidate's palm that far along its approach from
    the start (``START_BACK`` behind the aim) even if nothing touches yet, and its fingers close
    from there: a stand-off that keeps the open hand above a table (``robust``).
    ``palm_travel`` (C, finite) puts every palm exactly that far along instead, with no
    approach traced (every pair counts as placed): only for travels the caller knows stop
    short of every shape, such as the stand-off ladder's on the mean.

    ``X_WP_aim`` (C x 4 x 4): palm poses on the approach line (+z = approach);
    the hand starts ``START_BACK`` behind them. ``shape_ids`` picks which shapes
    of ``sdf`` to use (default: all). ``only`` (candidate indices) closes just those candidates,
    with the hand set-up of all of them: each gets what closing them all would give it (the
    sphere clusters, which steer the search, are taken on the first candidate)."""
    hand = hand or default_hand()
    if shape_ids is not None:
        sdf = sdf.select(shape_ids)
    spread = np.asarray(spread, dtype=float)
    setup = _hand_setup(hand, spread)
    X0 = np.array(X_WP_aim, dtype=float)
    if only is not None:
        only = np.asarray(only)
        if only.dtype == bool:
            raise ValueError("only: candidate indices, not a mask (use np.flatnonzero(mask))")
        only = only.astype(np.int64)
        if not np.array_equal(only, np.arange(len(X0))):   # all of them, in order: nothing to select
            setup = _setup_rows(setup, only)
        X0, spread = X0[only], spread[only]
        stop_travel = None if stop_travel is None else np.asarray(stop_travel, float)[only]
        palm_travel = None if palm_travel is None else np.asarray(palm_travel, float)[only]
    C, S = len(X0), len(sdf)
    a = X0[:, :3, 2]
    X0[:, :3, 3] -= START_BACK * a
    if palm_travel is not None:
        travel = np.repeat(np.asarray(palm_travel, float).reshape(C, 1), S, axis=1)
        touched = np.ones((C, S), bool)
    else:
        travel, touched = approach_travel(setup.open_points, setup.open_radii, X0, sdf, max_travel, iterations,
                                          groups=setup.open_groups)
    if stop_travel is not None:
        stop = np.asarray(stop_travel, float).reshape(C, 1)
        held_back = np.isfinite(stop) & (~touched | (travel > stop))
        travel = np.where(held_back, stop, travel)
        touched = touched | held_back
    X = np.repeat(X0[:, None], S, axis=1)
    X[:, :, :3, 3] += travel[..., None] * a[:, None, :]

    volume, floors, origin, R, h = _grid_args(sdf)
    g = setup.fingers
    fingers = (g["joint"], g["radial"], g["up"], g["normal"], g["prox_len"], g["prox_s"], g["prox_w"], g["dist_s"],
               g["dist_w"], g["prox_r"], g["dist_r"])
    prox_radii = np.repeat(g["prox_r"][:, None], g["prox_s"].shape[1], axis=1)
    dist_radii = np.repeat(g["dist_r"][:, None], g["dist_s"].shape[1], axis=1)
    # Flex the fingers: coupled until a link touches, then breakaway (per finger, every reached pair).
    theta, phi = kernels.close_fingers(X, touched, g["joint"], g["radial"], g["up"], g["normal"], g["prox_len"],
                                       g["prox_s"], g["prox_w"], prox_radii, g["dist_s"], g["dist_w"], dist_radii,
                                       g["coarse_prox_s"], g["coarse_prox_r"], g["coarse_prox_of"].astype(np.int64),
                                       g["coarse_prox_off"], g["coarse_dist_s"], g["coarse_dist_r"],
                                       g["coarse_dist_of"].astype(np.int64), g["coarse_dist_off"],
                                       g["prox_max"], g["dist_max"], float(DISTAL_COUPLING_RATIO),
                                       float(DISTAL_COUPLING_OFFSET), volume, floors, origin, R, h, h / 2, CONTACT_TOL,
                                       FINGER_ITERATIONS)
    joints = np.zeros((C, S, 7))
    joints[..., 0] = spread[:, None]
    joints[..., 1::2], joints[..., 2::2] = theta, phi
    # Each link's contact patch: its extreme touching spheres' surface points and outward normals.
    groups = setup.palm_groups
    coarse = (g["coarse_prox_s"], g["coarse_prox_r"], g["coarse_prox_of"].astype(np.int64), g["coarse_dist_s"],
              g["coarse_dist_r"], g["coarse_dist_of"].astype(np.int64))
    points, normals, in_contact = kernels.link_contacts(X, touched, theta, phi, setup.palm, setup.palm_radii,
                                                        groups.starts, groups.centres, groups.reach(kernels.PRUNE_RATE),
                                                        *fingers, *coarse, volume, floors, origin, R, h, CONTACT_TOL, PATCH)
    return ClosureResult(X, joints, touched, points, normals, in_contact)


def approach_travel(points: np.ndarray, radius: np.ndarray, X_start: np.ndarray, sdf: SignedDistanceBatch,
                    max_travel: float = 0.6, iterations: int = 64,
                    parts: np.ndarray | None = None, groups=None) -> tuple[np.ndarray, np.ndarray]:
    """How far rigid sphere sets can move along their pose's +z before touching each shape.

    points: C x M x 3 sphere centres in the frame of ``X_start`` (C x 4 x 4), radii M.
    Sphere tracing: each step is the smallest distance to the surface (less half a
    voxel), so no step can pass through it. The spheres are looked up in clusters
    (``cluster_spheres``; ``parts`` labels the sets that move rigidly, which no cluster mixes),
    so those far from the shape cost one lookup a cluster; ``groups``: those clusters, if known
    (``cluster_spheres(points, radius, parts)``). Returns (travel, touched), C x S."""
    volume, floors, origin, R, h = _grid_args(sdf)
    points = np.asarray(points, dtype=float)
    radius = np.broadcast_to(np.asarray(radius, float), points.shape[1:2])
    C, S = len(points), len(sdf)
    t_free = np.zeros((C, 1))
    if C == 0:
        return np.zeros((0, len(sdf))), np.zeros((0, len(sdf)), bool)
    groups = cluster_spheres(points, radius, parts) if groups is None else groups
    X_start = np.ascontiguousarray(X_start, dtype=float)
    fine = (np.ascontiguousarray(points[:, groups.order]), np.ascontiguousarray(radius[groups.order]), groups.starts,
            groups.offset, groups.centres, groups.reach(kernels.PRUNE_RATE), X_start)
    G = groups.centres.shape[1]
    # The clusters' enclosing spheres alone, each a cluster of one: where they touch, no fine sphere
    # does yet (a sphere's distance is its centre's less its radius, as for every sphere here).
    enclosing = groups.reach(1.0)
    coarse = (groups.centres, enclosing, np.arange(G + 1, dtype=np.int64), np.zeros(G), groups.centres, enclosing,
              X_start)
    steps = (origin, R, h, h / 2, CONTACT_TOL, max_travel, iterations)
    if len(sdf) > 1:
        # First on the union of the shapes (its distance is the smallest of theirs, so
        # nothing touches any shape before it touches the union), then on each shape from there.
        union = volume[:, :1].min(axis=0, keepdims=True)
        t_free = kernels.approach(*coarse, t_free, union, floors.min(keepdims=True), *steps)[0]
    t_coarse = kernels.approach(*coarse, np.ascontiguousarray(np.repeat(t_free, S, axis=1)), volume, floors, *steps)[0]
    return kernels.approach(*fine, np.ascontiguousarray(t_coarse), volume, floors, *steps)


def _finger_arrays(geoms: dict[int, FingerGeometry]) -> dict:
    g = [geoms[f] for f in FINGERS]
    stacked = {name: np.stack([getattr(x, name) for x in g]).astype(float)
               for name in ("joint", "radial", "up", "normal", "prox_s", "prox_w", "dist_s", "dist_w", "coarse_prox_s",
                            "coarse_prox_r", "coarse_prox_of", "coarse_prox_off", "coarse_dist_s", "coarse_dist_r",
                            "coarse_dist_of", "coarse_dist_off")}
    scalars = {name: np.array([getattr(x, name) for x in g], dtype=float)
               for name in ("prox_len", "prox_r", "dist_r", "prox_max", "dist_max")}
    return stacked | scalars
