"""Draw a trial's planning results (cloud, completed shapes, grasps) in a pydrake ``Meshcat``.

Everything goes under the relative path ``planning/`` (Meshcat makes it
``/drake/planning/...``), apart from the robot's ``/drake/visualizer/...`` and
the run's ``/drake/perception/...``, so ``clear_planning`` never touches them.

How this interacts with a recording saved with ``StaticHtml()`` (checked with
drake 1.51.1 and headless Chromium, see tests/test_meshcat_page.py):

- Meshcat animations hold only transforms and properties, never objects.
  ``SetObject``/``SetTriangleMesh`` always go straight into the scene tree,
  recording or not, and ``StaticHtml()`` is a snapshot of that tree: an object
  set at any time before ``StaticHtml()`` (before, during or after
  ``StartRecording``) is in the page, shown from the first frame, unless its
  ``visible`` property is animated. An object deleted before ``StaticHtml()``
  is not in the page at all.
- The functions here set static poses (``SetTransform`` without
  ``time_in_recording``), so the drawings sit still while the robot's
  recorded motion plays.
- To show the planning layer only for part of the recording, use
  ``show_planning_in_recording``: it writes ``visible`` keyframes straight
  into ``meshcat.get_mutable_recording()`` (not the live scene). Keyframes
  reach the page only through ``PublishRecording()``, so call it before
  ``PublishRecording()`` or publish again afterwards. A boolean track holds
  its first keyframe's value before that keyframe and its last one after the
  last, which is why the helper always writes both the "shown" and the
  "hidden" keyframe.
- When playback ends, Drake's default animation (one repetition,
  ``clamp_when_finished`` false) drops its tracks and the page shows the
  scene tree as it was at ``StaticHtml()`` again (the robot's last published
  pose, the planning layer's live ``visible``); with
  ``get_mutable_recording().set_clamp_when_finished(True)`` it keeps the last
  frame, e.g. the layer hidden by ``show_planning_in_recording``. A headless
  screenshot after a long virtual-time budget shows that end state.
- ``set_planning_visible`` changes the live scene (and so the snapshot); an
  animated ``visible`` track, once the page plays it, overrides it.
- Camera: ``frame_camera`` (``SetCameraPose``) is part of the snapshot, so a
  saved page opens looking at the planning scene; Meshcat's default camera is
  a few metres away and shows the whole station small.
"""

from __future__ import annotations

import numpy as np

PLANNING = "planning"

CLOUD_RGBA = (0.1, 0.8, 0.2, 1.0)
SAMPLE_RGBA = (0.25, 0.45, 0.95, 0.15)
MEAN_RGBA = (0.95, 0.55, 0.1, 0.7)
CHOSEN_RGBA = (0.95, 0.1, 0.55, 1.0)


def _rgba(c):
    from pydrake.geometry import Rgba

    return c if isinstance(c, Rgba) else Rgba(*map(float, c))


def draw_cloud(meshcat, points_W: np.ndarray, path: str = f"{PLANNING}/cloud", point_size: float = 0.003,
               rgba=CLOUD_RGBA) -> str:
    """The points (N x 3, world frame) as a Meshcat point cloud (green by default)."""
    from pydrake.perception import PointCloud

    pts = np.asarray(points_W, dtype=np.float32).reshape(-1, 3)
    cloud = PointCloud(len(pts))
    if len(pts):
        cloud.mutable_xyzs()[:] = pts.T
    meshcat.SetObject(path, cloud, point_size=point_size, rgba=_rgba(rgba))
    return path


def _set_mesh(meshcat, path: str, mesh, rgba) -> None:
    vertices = np.asarray(mesh.vertices, dtype=np.float64).T  # 3 x N, Fortran order as the binding wants
    faces = np.asarray(mesh.faces, dtype=np.int32).T
    meshcat.SetTriangleMesh(path, np.asfortranarray(vertices), np.asfortranarray(faces), _rgba(rgba))


# Faces each faint sampled shape is drawn with: at the completion's full resolution (about 19,000
# faces) the 20 samples were half of a saved page's 20 MB, and no one can tell them apart faint.
SAMPLE_DISPLAY_FACES = 3000


def display_mesh(mesh, faces: int = SAMPLE_DISPLAY_FACES):
    """``mesh`` with at most ``faces`` faces (quadric decimation), for drawing only."""
    if len(mesh.faces) <= faces:
        return mesh
    return mesh.simplify_quadric_decimation(face_count=faces)


# The sampled shapes' standard deviation of occupancy drawn brightest on the mean shape: 0.25
# (samples split about 3:1 on whether the point is inside); 0.5 is the most two outcomes can give.
DISAGREEMENT_BRIGHTEST = 0.25


def vertex_disagreement(vertices_W: np.ndarray, samples: np.ndarray, frame) -> np.ndarray:
    """(V,) how much the MC-dropout samples disagree at each vertex: the standard deviation over
    the samples of their occupancy probability there (trilinear in each sample's grid).
    ``samples``: S x n^3 probabilities on ``frame`` (a ``geometry.grids.GridFrame``)."""
    from scipy.ndimage import map_coordinates

    n = frame.size
    grids = np.asarray(samples, dtype=float).reshape(-1, n, n, n)
    coords = (frame.to_index(np.asarray(vertices_W, float)) - 0.5).T     # voxel i's centre is at i + 0.5
    values = np.stack([map_coordinates(g, coords, order=1, mode="nearest") for g in grids])
    return values.std(axis=0)


def disagreement_colours(disagreement: np.ndarray, cmap: str = "magma") -> np.ndarray:
    """RGB (V x 3): dark where the samples agree, bright where they split (``DISAGREEMENT_BRIGHTEST``)."""
    from matplotlib import colormaps

    scale = np.clip(np.asarray(disagreement, float) / DISAGREEMENT_BRIGHTEST, 0.0, 1.0)
    return colormaps[cmap](0.15 + 0.85 * scale)[:, :3]


def draw_shapes(meshcat, mean_mesh, sample_meshes, path: str = f"{PLANNING}/shapes", mean_rgba=MEAN_RGBA,
                sample_rgba=SAMPLE_RGBA, disagreement: np.ndarray | None = None) -> list[str]:
    """The completed mean shape (fairly opaque) and the sampled shapes (faint, one colour; each
    decimated to ``SAMPLE_DISPLAY_FACES``). With ``disagreement`` (one value per mean-shape vertex,
    ``vertex_disagreement``) the mean shape is coloured by it instead: where the samples split.

    Meshes (``trimesh.Trimesh``, world frame) go to ``<path>/mean`` and
    ``<path>/samples/NN``; whatever was under ``path`` before is removed first,
    so fewer samples than last time leave no stale ones. ``mean_mesh`` may be
    None. Returns the paths set."""
    meshcat.Delete(path)
    paths = []
    for i, mesh in enumerate(sample_meshes):
        p = f"{path}/samples/{i:02d}"
        _set_mesh(meshcat, p, display_mesh(mesh), sample_rgba)
        paths.append(p)
    if mean_mesh is not None:
        if disagreement is None:
            _set_mesh(meshcat, f"{path}/mean", mean_mesh, mean_rgba)
        else:
            meshcat.SetTriangleColorMesh(
                f"{path}/mean", np.asfortranarray(np.asarray(mean_mesh.vertices, dtype=np.float64).T),
                np.asfortranarray(np.asarray(mean_mesh.faces, dtype=np.int32).T),
                np.asfortranarray(disagreement_colours(disagreement).T))
        paths.append(f"{path}/mean")
    return paths


def score_colours(scores: np.ndarray, cmap: str = "viridis") -> np.ndarray:
    """RGBA (K x 4) per score on ``cmap``, scaled so the best (largest) score is the
    colormap's top (bright for viridis); equal scores all get the top; a
    non-finite score is grey."""
    import matplotlib

    s = np.asarray(scores, dtype=float).reshape(-1)
    finite = np.isfinite(s)
    out = np.tile([0.5, 0.5, 0.5, 1.0], (len(s), 1))
    if finite.any():
        lo, hi = s[finite].min(), s[finite].max()
        u = np.ones(len(s)) if hi <= lo else (s - lo) / (hi - lo)
        out[finite] = matplotlib.colormaps[cmap](np.clip(u[finite], 0.0, 1.0))
    return out


def draw_grasps(meshcat, X_WP: np.ndarray, scores: np.ndarray, chosen: int | None = None,
                path: str = f"{PLANNING}/grasps", length: float = 0.08, radius: float = 0.0015,
                spread_width: float = 0.05, cmap: str = "viridis", chosen_rgba=CHOSEN_RGBA) -> list[str]:
    """Palm poses (K x 4 x 4, world frame) as approach arrows coloured by score.

    Each grasp ``<path>/NNN`` is posed at X_WP and drawn in the palm frame:
    a shaft along +z ending in a cone whose tip is the palm origin (the
    approach), and a bar along palm x through the tip (the spread axis).
    Colours come from ``score_colours`` (viridis: best = bright yellow); the
    ``chosen`` grasp is magenta and twice as thick, and drawn as
    ``<path>/NNN`` like the rest. Whatever was under ``path`` is removed first.
    Returns the grasp paths."""
    from pydrake.geometry import Box, Cylinder, MeshcatCone
    from pydrake.math import RigidTransform, RollPitchYaw

    X = np.asarray(X_WP, dtype=float).reshape(-1, 4, 4)
    s = np.asarray(scores, dtype=float).reshape(-1)
    if len(s) != len(X):
        raise ValueError(f"draw_grasps: {len(X)} poses but {len(s)} scores")
    if chosen is not None and not 0 <= chosen < len(X):
        raise ValueError(f"draw_grasps: chosen={chosen} is not one of the {len(X)} grasps")
    colours = score_colours(s, cmap)
    meshcat.Delete(path)
    flip = RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.0, 0.0, 0.0])  # cone: tip at origin, body along -z
    paths = []
    for k in range(len(X)):
        g = f"{path}/{k:03d}"
        is_chosen = k == chosen
        r = radius * (2.0 if is_chosen else 1.0)
        colour = _rgba(chosen_rgba if is_chosen else colours[k])
        tip_h, tip_r = 8 * r + 0.004, 3 * r + 0.002
        shaft = max(length - tip_h, 1e-3)
        meshcat.SetTransform(g, np.ascontiguousarray(X[k]))
        meshcat.SetObject(f"{g}/shaft", Cylinder(r, shaft), colour)
        meshcat.SetTransform(f"{g}/shaft", RigidTransform([0.0, 0.0, -tip_h - shaft / 2]))
        meshcat.SetObject(f"{g}/tip", MeshcatCone(tip_h, tip_r, tip_r), colour)
        meshcat.SetTransform(f"{g}/tip", flip)
        meshcat.SetObject(f"{g}/spread", Box(spread_width, 1.5 * r, 1.5 * r), colour)
        paths.append(g)
    return paths


def frame_camera(meshcat, points_W: np.ndarray, distance: float | None = None, azimuth_deg: float = -60.0,
                 elevation_deg: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Point the (perspective) camera at the centre of ``points_W`` (anything N x 3:
    cloud, mesh vertices, palm positions) from ``distance`` (default: 3x the
    points' radius, at least 0.4 m). Returns (camera, target) in the world."""
    pts = np.asarray(points_W, dtype=float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = (lo + hi) / 2
    if distance is None:
        distance = max(3.0 * float(np.linalg.norm(hi - lo)) / 2, 0.4)
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    camera = target + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    meshcat.SetCameraPose(camera, target)
    return camera, target


def clear_planning(meshcat, path: str = PLANNING) -> None:
    """Remove everything these functions drew (the robot's visualizer is untouched)."""
    meshcat.Delete(path)


def set_planning_visible(meshcat, visible: bool, path: str = PLANNING) -> None:
    """Show or hide the planning layer in the live scene (and so in a later ``StaticHtml()``)."""
    meshcat.SetProperty(path, "visible", bool(visible))


def _full_path(path: str) -> str:
    return path if path.startswith("/") else f"/drake/{path}"


def show_planning_in_recording(meshcat, shown_from: float = 0.0, hidden_from: float | None = None,
                               path: str = PLANNING) -> None:
    """Animate the planning layer's visibility in the recording: hidden before
    ``shown_from`` (if it is after the recording's start), shown from
    ``shown_from``, hidden again from ``hidden_from`` (None: to the end).

    Writes keyframes into ``meshcat.get_mutable_recording()`` directly, so it
    works whether or not a recording is running and leaves the live scene as
    it is; the keyframes reach a page only with ``PublishRecording()`` (call it
    after this, again if it was already called)."""
    if hidden_from is not None and hidden_from <= shown_from:
        raise ValueError(f"hidden_from ({hidden_from}) must come after shown_from ({shown_from})")
    animation = meshcat.get_mutable_recording()
    full = _full_path(path)
    start = animation.start_time()
    if shown_from > start:
        animation.SetProperty(animation.frame(start), full, "visible", False)
    animation.SetProperty(animation.frame(max(shown_from, start)), full, "visible", True)
    if hidden_from is not None:
        animation.SetProperty(animation.frame(hidden_from), full, "visible", False)
