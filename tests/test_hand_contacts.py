"""Issue 10 items 1-3 and 6: the planner's hand is the model file's, densely sampled, with patches.

Known answers on boxes, against the exact box distance (not the grid the planner
uses): no hand part ends up more than the spheres' sag inside a face or an edge,
the first part to arrive stops within the contact tolerance, and a flat face
gives a patch of contact points, not one.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from usn_drake.grasping.candidates import palm_pose
from usn_drake.grasping.closure import CONTACT_LINK, CONTACT_TOL, LINKS, PATCH, close_hand
from usn_drake.grasping.hand_model import default_hand, finger_link_poses
from usn_drake.grasping.hand_spheres import CONTACT_SAG, RIM_SPHERE_RADIUS, palm_spheres, rectangle_grid
from usn_drake.grasping.sdf import sdf_from_mesh

GRID_ERROR = 0.0003   # m: sdf_from_mesh's distances near the surface (measured 0.18 mm on a sphere)
# The corner case on a finer grid: near a convex corner the distance is convex and its trilinear
# interpolation overestimates it (a blunter corner: measured 0.12 mm more of it at 1.5 mm voxels).
VOXEL = {"face": 0.0015, "edge": 0.0015, "edge_skew": 0.0015, "corner": 0.00075}


def box_distance(points: np.ndarray, half: np.ndarray, X_WB: np.ndarray) -> np.ndarray:
    """Exact signed distance of world points to a box (half extents ``half``, pose ``X_WB``)."""
    p = (points - X_WB[:3, 3]) @ X_WB[:3, :3]
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def palm_link_surface(spread: float, spacing: float = 0.001) -> np.ndarray:
    """Points on the faces of the boxes rigid with the palm (palm, thumb housing, knuckles), palm frame."""
    hand = default_hand()
    X = {"bh_base": hand.X_P0["bh_base"]}
    for f in (1, 2):
        X.update(finger_link_poses(hand, f, spread, 0.0, 0.0))
    out = []
    for box in hand.boxes:
        if box.link == "bh_base" or box.link.endswith("knuckle"):
            half = box.size / 2
            axes = [np.linspace(-h, h, max(2, int(2 * h / spacing) + 1)) for h in half]
            g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            g = g[np.isclose(np.abs(g), half).any(axis=1)]       # the faces only
            T = X[box.link] @ box.X_LB
            out.append(g @ T[:3, :3].T + T[:3, 3])
    return np.concatenate(out)


def test_sphere_layout_keeps_the_sag():
    """Between any four neighbouring spheres a flat face sits at most CONTACT_SAG deep."""
    r = 0.012
    grid = rectangle_grid(0.07, 0.05, r)
    # The deepest point between spheres: the farthest any face point is from every sphere centre.
    u, v = np.meshgrid(np.linspace(-0.035, 0.035, 141), np.linspace(-0.025, 0.025, 101), indexing="ij")
    face = np.stack([u.ravel(), v.ravel()], 1)
    gap = np.min(np.linalg.norm(face[:, None] - grid[None], axis=-1), axis=1).max()
    sag = r - np.sqrt(r * r - gap * gap)
    assert sag <= CONTACT_SAG + 1e-9
    assert len(grid) < 1.5 * len(rectangle_grid(0.07, 0.05, r, sag=CONTACT_SAG * 1.5)) + 40   # not absurdly dense


BOX_POSES = {  # cube rotations (about x then z) so that a face, an edge or a corner meets the palm
    "face": (0.0, 0.0),
    "edge": (np.pi / 4, 0.0),
    "edge_skew": (np.pi / 4, 0.37),
    "corner": (np.arctan(1 / np.sqrt(2)), np.pi / 4),
}


@pytest.mark.parametrize("pose", list(BOX_POSES))
@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.0071, -0.0123), (-0.0188, 0.0047)])
def test_palm_stops_on_a_cube_within_the_tolerance(pose, offset):
    """Top-down onto a 6 cm cube showing a face, an edge or a corner, at offsets that put the
    feature between sphere centres: at the stop no palm-link box is more than the sag (plus the
    grid's error) inside the cube, and the nearest is within the contact tolerance of it."""
    from scipy.spatial.transform import Rotation

    half = np.full(3, 0.03)
    ax, az = BOX_POSES[pose]
    X_WB = np.eye(4)
    X_WB[:3, :3] = Rotation.from_euler("zx", [az, ax]).as_matrix()
    box = trimesh.creation.box(extents=2 * half, transform=X_WB)
    sdf = sdf_from_mesh(box, voxel_size=VOXEL[pose])
    top = float(box.bounds[1, 2])
    X = palm_pose(np.array([offset[0], offset[1], top + 0.12]), np.array([0.0, 0.0, -1.0]), 0.3)
    r = close_hand(X[None], np.zeros(1), sdf)
    assert r.touched[0, 0] and r.link_touching[0, 0, 0], "the palm link must be what stops the approach"
    X_WP = r.X_WP[0, 0]
    # The planner's surfaces (its spheres) at the stop: none inside the true cube, the nearest
    # within the contact tolerance.
    spheres = palm_spheres(default_hand())
    centres = spheres.centres(default_hand(), np.zeros(1))[0] @ X_WP[:3, :3].T + X_WP[:3, 3]
    gap = box_distance(centres, half, X_WB) - spheres.radii
    assert gap.min() >= -GRID_ERROR and gap.min() <= CONTACT_TOL + GRID_ERROR, f"{pose}: {1000 * gap.min():.2f} mm"
    # The model file's sharp boxes (open hand; the fingers do not move the palm): within the sag on
    # faces, and at their edges within the rim spheres' rounding, RIM(1 - 1/sqrt 2) at 45 degrees.
    pts = palm_link_surface(0.0) @ X_WP[:3, :3].T + X_WP[:3, 3]
    d = box_distance(pts, half, X_WB)
    rounding = RIM_SPHERE_RADIUS * (1 - np.sqrt(0.5))
    assert d.min() >= -(max(CONTACT_SAG, rounding) + GRID_ERROR), f"{pose}: a part {-1000 * d.min():.2f} mm inside"
    assert d.min() <= CONTACT_TOL + GRID_ERROR, f"{pose}: stopped {1000 * d.min():.2f} mm short"


def test_a_flat_face_gives_a_contact_patch():
    """Top-down on an 8 x 8 cm top face: the knuckles and thumb housing land flat on it and the palm
    link reports a patch of contacts spanning centimetres, not one point; each finger link that
    closes flat against a side face (its joint axis lies in the face) touches with both sphere rows."""
    box = trimesh.creation.box(extents=(0.08, 0.08, 0.10))
    sdf = sdf_from_mesh(box)
    X = palm_pose(np.array([0.0, 0.0, 0.2]), np.array([0.0, 0.0, -1.0]), 0.0)
    r = close_hand(X[None], np.zeros(1), sdf)
    ic, pts = r.in_contact[0, 0], r.contact_points[0, 0]
    palm = ic & (CONTACT_LINK == 0)
    assert palm.sum() >= 3
    span = np.ptp(pts[palm], axis=0)
    assert span[0] > 0.015 and span[1] > 0.015, span
    assert np.allclose(pts[palm][:, 2], 0.05, atol=GRID_ERROR)      # on the top face
    fingers = [l for l in range(1, len(LINKS)) if r.link_touching[0, 0, l]]
    assert fingers
    for l in fingers:
        slots = ic & (CONTACT_LINK == l)
        assert 2 <= slots.sum() <= PATCH
        assert np.ptp(pts[slots], axis=0).max() > 0.004, LINKS[l]   # the two rows are 5-6 mm apart


def test_the_planner_hand_has_the_knuckles_and_the_thumb_housing():
    """Item 1: what stands proud of the palm in the model file is in the planner's palm link."""
    spheres = palm_spheres(default_hand())
    top = spheres.centres(default_hand(), np.array([0.0]))[0]
    surface = top[:, 2] + spheres.radii
    assert np.isclose(surface.max(), 0.010)                # knuckles and housing: 1 cm proud
    assert np.isclose(np.min(surface), 0.0)                # the palm face
    assert set(spheres.knuckle) == {1, 2}
    housing = top[(surface > 0.005) & (top[:, 1] > 0)]       # +y: towards the thumb
    assert len(housing) and np.all(np.abs(housing[:, 0]) < 0.015)
