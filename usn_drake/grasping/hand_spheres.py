"""The hand's contact surfaces as sets of spheres, dense enough that nothing slips between them.

Every collision box of ``models/barrett/bh282.sdf`` that can touch an object
(the palm face, the knuckles of fingers 1 and 2, the thumb's housing and the
six finger links) is covered by spheres whose centres lie at their radius
under the touching faces. Where two neighbouring spheres meet, a flat object
face can sit at most ``CONTACT_SAG`` inside the box; a thin edge or rim, at
most the same. Spheres, not points, because sphere tracing needs a radius
(a step never longer than the distance to the surface is safe) and because
a sphere's distance is one signed-distance lookup.

Each sphere also carries a 2D coordinate on its surface (along and across a
finger link, palm x and y on the palm), from which a touching region's extreme
spheres are picked as the corners of its contact patch.

For the approach a coarse layer comes with it: enclosing spheres of blocks
of fine ones, so the hand can travel most of the way on a few dozen lookups.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from usn_drake.grasping.hand_model import FINGERS, BarrettHandModel, default_hand, finger_link_poses

CONTACT_SAG = 0.0005        # m: the deepest a flat face can lie between neighbouring spheres
PALM_SPHERE_RADIUS = 0.015  # m: palm-face and knuckle-top spheres (the box edges are rounded this much)
RIM_SPHERE_RADIUS = 0.004   # m: rows of small spheres along each face's edges, which the large ones round off
RIM_ROW_SPACING = 0.0025    # m: between those rows (inwards)
COARSE_GROUP = 12           # fine spheres per coarse enclosing sphere (the approach's first pass)


def _half_cell(radius: float, sag: float) -> float:
    """Largest half-diagonal of a grid cell whose four corner spheres leave at most ``sag`` between them."""
    return float(np.sqrt(max(2 * radius * sag - sag * sag, 0.0)))


def rectangle_grid(length_u: float, length_v: float, radius: float, sag: float = CONTACT_SAG) -> np.ndarray:
    """(u, v) sphere centres covering a rectangle of centre lines ``length_u`` x ``length_v``
    (the face shrunk by the radius on each side), with the fewest spheres that keep the sag.

    A row of spheres (``length_v`` = 0) needs spacing <= 2 h; a grid needs its cells' half-diagonals <= h."""
    h = _half_cell(radius, sag)
    best = None
    for nv in range(1, 64):
        dv = length_v / (nv - 1) if nv > 1 else (0.0 if length_v < 1e-9 else np.inf)
        room = h * h - (dv / 2) ** 2
        if room <= 0:
            continue
        du_max = 2 * np.sqrt(room)
        nu = 1 if length_u < 1e-9 else int(np.ceil(length_u / du_max - 1e-9)) + 1
        if best is None or nu * nv < best[0] * best[1]:
            best = (nu, nv)
        if nv > 1 and dv < h / 4:
            break
    nu, nv = best
    u = np.linspace(-length_u / 2, length_u / 2, nu) if nu > 1 else np.zeros(1)
    v = np.linspace(-length_v / 2, length_v / 2, nv) if nv > 1 else np.zeros(1)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


@dataclass(frozen=True)
class FingerLinkSpheres:
    """A finger link's spheres: ``along`` its length from the joint, ``across`` it (along the
    joint axis, which flexion does not move), all of one radius (half the link's thickness)."""

    along: np.ndarray
    across: np.ndarray
    radius: float

    def coarse(self, count: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``count`` spheres on the centre line enclosing the fine ones (positions along, radii, which
        coarse sphere holds each fine one and how far from its centre): flexing on them first is
        safe, and costs a few lookups a step."""
        edges = np.linspace(self.along.min(), self.along.max(), count + 1)
        centres = (edges[:-1] + edges[1:]) / 2
        group = np.clip(np.searchsorted(edges, self.along, side="right") - 1, 0, count - 1)
        offset = np.hypot(self.along - centres[group], self.across)
        radii = np.array([np.max(offset[group == g]) + self.radius for g in range(count)])
        return centres, radii, group.astype(np.int64), offset


@dataclass(frozen=True)
class PalmSpheres:
    """Spheres rigid with the palm once the spread is set: the palm face, the thumb's housing
    (fixed) and the knuckles of fingers 1 and 2 (turning with the spread)."""

    fixed: np.ndarray                     # M0 x 3, palm frame
    knuckle: dict[int, np.ndarray]        # finger -> M_k x 3, in that knuckle's link frame
    radii: np.ndarray                     # M0 + sum M_k, in ``centres`` order (thin boxes get smaller spheres)

    def centres(self, hand: BarrettHandModel, spread: np.ndarray) -> np.ndarray:
        """C x M x 3 palm-frame centres for C spreads (fixed spheres first, then each knuckle's)."""
        spread = np.asarray(spread, float).reshape(-1)
        out = [np.broadcast_to(self.fixed, (len(spread),) + self.fixed.shape)]
        for f, local in self.knuckle.items():
            X = finger_link_poses(hand, f, spread, np.zeros_like(spread), np.zeros_like(spread))[f"bh_finger{f}_knuckle"]
            out.append(np.einsum("cij,mj->cmi", X[:, :3, :3], local) + X[:, None, :3, 3])
        return np.ascontiguousarray(np.concatenate(out, axis=1))

    @property
    def parts(self) -> np.ndarray:
        """Which rigid part each sphere of ``centres`` belongs to: 0 fixed, then one per knuckle."""
        return np.concatenate([np.zeros(len(self.fixed), int)]
                              + [np.full(len(k), i + 1) for i, k in enumerate(self.knuckle.values())])


def _rim_spheres(size_u: float, size_v: float, rim: float, sag: float = CONTACT_SAG) -> np.ndarray:
    """(u, v) centres of a row of ``rim``-radius spheres just inside a face's edges, so the
    edges, which the large spheres round off by their radius, stand out no more than ``sag``
    along the row (between the row and the large spheres a little more: measured in tests)."""
    hu, hv = size_u / 2 - rim, size_v / 2 - rim
    step = 2 * _half_cell(rim, sag)
    corners = np.array([[-hu, -hv], [hu, -hv], [hu, hv], [-hu, hv], [-hu, -hv]])
    out = []
    for a, b in zip(corners[:-1], corners[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + (b - a) * (np.arange(n) / n)[:, None])
    return np.concatenate(out)


def _top_face_spheres(size: np.ndarray, X_FB: np.ndarray, radius: float, up: np.ndarray,
                      sag: float = CONTACT_SAG) -> tuple[np.ndarray, np.ndarray]:
    """Spheres under the face of box (full extents ``size``, pose ``X_FB`` in frame F) whose outward
    normal is ``up`` (a unit axis of F), in frame F."""
    R, c = X_FB[:3, :3], X_FB[:3, 3]
    axis = int(np.argmax(np.abs(R.T @ up)))            # the box axis along ``up``
    sign = float(np.sign((R.T @ up)[axis]))
    u, v = [a for a in range(3) if a != axis]
    r = min(radius, size[axis] / 2)
    grid = rectangle_grid(max(size[u] - 2 * r, 0.0), max(size[v] - 2 * r, 0.0), r)
    # Rows of small spheres inwards from the edges until the large spheres' own band (where they
    # are within the sag of the face) begins.
    rows, inset = [], 0.0
    while r > RIM_SPHERE_RADIUS and inset + RIM_SPHERE_RADIUS < r - _half_cell(r, sag):
        rows.append(_rim_spheres(size[u] - 2 * inset, size[v] - 2 * inset, RIM_SPHERE_RADIUS))
        inset += RIM_ROW_SPACING
    rim = np.concatenate(rows) if rows else np.zeros((0, 2))
    uv = np.concatenate([grid, rim])
    radii = np.concatenate([np.full(len(grid), r), np.full(len(rim), RIM_SPHERE_RADIUS)])
    local = np.zeros((len(uv), 3))
    local[:, u], local[:, v] = uv[:, 0], uv[:, 1]
    local[:, axis] = sign * (size[axis] / 2 - radii)
    return local @ R.T + c, radii


@lru_cache(maxsize=4)
def palm_spheres(hand: BarrettHandModel | None = None, radius: float = PALM_SPHERE_RADIUS) -> PalmSpheres:
    """The palm face and every box standing proud of it (thumb housing, knuckles), from the model file."""
    hand = hand or default_hand()
    up = np.array([0.0, 0.0, 1.0])
    X_PB = hand.X_P0["bh_base"]
    radii = []

    def add(parts: list) -> np.ndarray:
        for _, r in parts:
            radii.append(r)
        return np.concatenate([p for p, _ in parts])

    fixed = add([_top_face_spheres(b.size, X_PB @ b.X_LB, radius, up) for b in hand.boxes if b.link == "bh_base"])
    knuckle = {}
    for f in FINGERS:
        name = f"bh_finger{f}_knuckle"
        boxes = [b for b in hand.boxes if b.link == name]
        if boxes:
            # In the knuckle's own frame its +z is the palm's +z (the spread turns about it).
            knuckle[f] = add([_top_face_spheres(b.size, b.X_LB, radius, up) for b in boxes])
    return PalmSpheres(fixed, knuckle, np.concatenate(radii))


@lru_cache(maxsize=8)
def finger_link_spheres(link: str, hand: BarrettHandModel | None = None) -> FingerLinkSpheres:
    """Spheres of a finger link's box (``bh_finger2_distal``, ...): radius half its thickness
    (link z), centres on its mid-plane covering its length (link x) and width (link y)."""
    hand = hand or default_hand()
    box = next(b for b in hand.boxes if b.link == link)
    length, width, thick = box.size
    r = thick / 2
    grid = rectangle_grid(max(length - 2 * r, 0.0), max(width - 2 * r, 0.0), r)
    centre_x, centre_y = box.X_LB[0, 3], box.X_LB[1, 3]
    # The link's end faces are covered too: the first and last spheres sit on them less the radius,
    # and the finger tip's end (where a pinch touches) is flat up to the corner rounding.
    return FingerLinkSpheres(np.ascontiguousarray(grid[:, 0] + centre_x), np.ascontiguousarray(grid[:, 1] + centre_y),
                             float(r))


@dataclass(frozen=True)
class SphereClusters:
    """Fine spheres grouped for pruning: members of cluster g are ``order[starts[g]:starts[g + 1]]``;
    ``centres`` (C x G x 3) are the clusters' centres, ``spread`` (G) the farthest member centre
    from its cluster's centre over all candidates, ``radius`` (G) the largest member radius."""

    order: np.ndarray
    starts: np.ndarray
    centres: np.ndarray
    spread: np.ndarray
    radius: np.ndarray
    offset: np.ndarray      # M, in ``order``: each member centre's farthest distance from its cluster's centre

    def reach(self, lipschitz: float) -> np.ndarray:
        """How far below its centre's distance a member's surface can be, for a distance that
        falls at most ``lipschitz`` per metre: a cluster whose centre is farther than this beyond
        a distance cannot hold a sphere nearer than it."""
        return lipschitz * self.spread + self.radius


def cluster_spheres(points: np.ndarray, radius: np.ndarray, parts: np.ndarray | None = None,
                    per_cluster: int = COARSE_GROUP, seed: int = 0) -> SphereClusters:
    """Clusters of about ``per_cluster`` nearby spheres (C x M x 3 centres, radii M), never mixing
    ``parts`` (M labels of sets that move rigidly: the palm, each knuckle, each link): k-means per
    part on the first candidate's centres. Members stay the same for every candidate, and
    ``spread`` covers the worst one."""
    from scipy.cluster.vq import kmeans2

    C, M, _ = points.shape
    parts = np.zeros(M, int) if parts is None else np.asarray(parts)
    label = np.zeros(M, int)
    next_label = 0
    for part in np.unique(parts):
        members = np.flatnonzero(parts == part)
        k = max(1, min(len(members), int(np.ceil(len(members) / per_cluster))))
        if k > 1:
            _, sub = kmeans2(points[0, members], k, minit="++", seed=seed)
        else:
            sub = np.zeros(len(members), int)
        label[members] = next_label + sub
        next_label += k
    order = np.argsort(label, kind="stable")
    used, counts = np.unique(label, return_counts=True)
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    centres = np.stack([points[:, label == g].mean(axis=1) for g in used], axis=1)
    spread = np.array([np.linalg.norm(points[:, label == g] - centres[:, j:j + 1], axis=-1).max()
                       for j, g in enumerate(used)])
    rad = np.array([np.max(radius[label == g]) for g in used], float)
    index = np.searchsorted(used, label)
    offset = np.linalg.norm(points - centres[:, index], axis=-1).max(axis=0)
    return SphereClusters(order, starts, np.ascontiguousarray(centres), spread, rad,
                          np.ascontiguousarray(offset[order]))
