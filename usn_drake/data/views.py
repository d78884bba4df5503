"""What a depth camera sees of a mesh: fast single-view partial clouds.

Ray casting with trimesh's Embree backend, one ray per pixel of the station
camera's intrinsics, but only inside the image rectangle the object's bounding
box projects to, so a view costs a few milliseconds. Depth is the camera-frame
z, as in Drake's depth images. An optional sensor model adds depth-dependent
axial noise and missing pixels.

``ViewAugmentation`` varies what a fixed camera model would repeat in every
training view: the sensor's noise level and pixel loss, a part of
the object hidden behind something nearer the camera, the camera's distance,
elevation, aim and roll about its axis, and the object's scale. It is applied
while rendering, not to the finished grids, because each of these changes the
cloud before the Varley fit: an occluded cloud is smaller and gets its own
grid frame, exactly as at the station, which no edit of a fitted grid gives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int = 640
    height: int = 480
    fx: float = 579.4112549695428   # 45 degree vertical field of view at 480 rows
    fy: float = 579.4112549695428
    cx: float = 319.5               # Drake's convention: the centre of the pixel grid
    cy: float = 239.5

    @staticmethod
    def from_fov_y(width: int, height: int, fov_y_deg: float) -> "CameraIntrinsics":
        f = height / 2 / np.tan(np.deg2rad(fov_y_deg) / 2)
        return CameraIntrinsics(width, height, f, f, width / 2 - 0.5, height / 2 - 0.5)


@dataclass(frozen=True)
class DepthNoise:
    """Structured-light depth sensor model.

    Axial noise sigma(z) = a + b (z - 0.4)^2 metres (Nguyen, Izadi and Lovell,
    3DIMPVT 2012, for the Kinect), pixels lost at random, and pixels lost where
    the surface is seen at a grazing angle.
    """

    sigma_a: float = 0.0012
    sigma_b: float = 0.0019
    dropout: float = 0.02
    grazing_cos: float = 0.15


@dataclass(frozen=True)
class ViewAugmentation:
    """Ranges for randomised training views (each a (low, high) uniform range)."""

    noise_scale: tuple[float, float] = (0.5, 3.0)      # multiplies DepthNoise's sigma_a and sigma_b
    dropout: tuple[float, float] = (0.0, 0.15)         # pixels lost at random
    grazing_cos: tuple[float, float] = (0.05, 0.3)
    occlusion_probability: float = 0.5
    occlusion_fraction: tuple[float, float] = (0.1, 0.45)  # of the object's visible pixels
    distance: tuple[float, float] = (0.4, 1.0)         # metres (the plain band: 0.5-0.8)
    elevation_deg: tuple[float, float] = (5.0, 75.0)   # (the plain band: 10-60)
    target_jitter: float = 0.03                        # metres, std of the aim point
    roll_deg: float = 15.0                             # camera roll about its optical axis, +-
    scale: tuple[float, float] = (0.8, 1.25)           # isotropic object scale
    anisotropy: float = 0.15                           # extra per-axis scale, +-

    def noise(self, rng: np.random.Generator, base: DepthNoise = DepthNoise()) -> DepthNoise:
        k = rng.uniform(*self.noise_scale)
        return DepthNoise(base.sigma_a * k, base.sigma_b * k, rng.uniform(*self.dropout),
                          rng.uniform(*self.grazing_cos))

    def object_scale(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(*self.scale) * (1.0 + rng.uniform(-self.anisotropy, self.anisotropy, 3))

    def viewpoint(self, rng: np.random.Generator, target: np.ndarray) -> np.ndarray:
        return sample_viewpoint(rng, target, distance=self.distance, elevation_deg=self.elevation_deg,
                                jitter=self.target_jitter, roll_deg=self.roll_deg)

    def occlude(self, view: "PartialView", rng: np.random.Generator) -> "PartialView":
        """With ``occlusion_probability``, hide part of the view (see ``occlude_view``)."""
        if rng.random() >= self.occlusion_probability:
            return view
        return occlude_view(view, rng, rng.uniform(*self.occlusion_fraction))


@dataclass
class PartialView:
    points_W: np.ndarray      # N x 3, world frame
    points_C: np.ndarray      # N x 3, camera frame
    pixels: np.ndarray        # N x 2 (u, v)
    X_WC: np.ndarray          # 4 x 4 camera pose


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera pose (Drake camera axes: x right, y down, z forward) looking at ``target``."""
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along `up`
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    X = np.eye(4)
    X[:3, :3] = np.stack([x, y, z], axis=1)
    X[:3, 3] = eye
    return X


def _pixel_window(mesh: trimesh.Trimesh, X_WC: np.ndarray, K: CameraIntrinsics) -> tuple[slice, slice] | None:
    """Image rows and columns the mesh's bounding box can cover (None if all behind)."""
    corners = trimesh.bounds.corners(mesh.bounds)
    p_C = (corners - X_WC[:3, 3]) @ X_WC[:3, :3]
    if np.all(p_C[:, 2] <= 1e-6):
        return None
    if np.any(p_C[:, 2] <= 1e-6):  # straddles the camera plane: cast the whole image
        return slice(0, K.height), slice(0, K.width)
    u = K.fx * p_C[:, 0] / p_C[:, 2] + K.cx
    v = K.fy * p_C[:, 1] / p_C[:, 2] + K.cy
    u0, u1 = int(np.clip(np.floor(u.min()) - 1, 0, K.width)), int(np.clip(np.ceil(u.max()) + 2, 0, K.width))
    v0, v1 = int(np.clip(np.floor(v.min()) - 1, 0, K.height)), int(np.clip(np.ceil(v.max()) + 2, 0, K.height))
    if u0 >= u1 or v0 >= v1:
        return None
    return slice(v0, v1), slice(u0, u1)


def render_partial_view(mesh: trimesh.Trimesh, X_WC: np.ndarray, K: CameraIntrinsics = CameraIntrinsics(),
                        noise: DepthNoise | None = None, rng: np.random.Generator | None = None,
                        z_range: tuple[float, float] = (0.1, 3.0)) -> PartialView:
    """The points of ``mesh`` (world frame) that the camera at ``X_WC`` sees."""
    X_WC = np.asarray(X_WC, dtype=float)
    empty = PartialView(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 2), dtype=np.int64), X_WC)
    window = _pixel_window(mesh, X_WC, K)
    if window is None:
        return empty
    rows, cols = window
    vv, uu = np.mgrid[rows, cols]
    uu, vv = uu.ravel(), vv.ravel()
    dirs_C = np.stack([(uu - K.cx) / K.fx, (vv - K.cy) / K.fy, np.ones(uu.size)], axis=1)
    dirs_W = dirs_C @ X_WC[:3, :3].T
    origins = np.broadcast_to(X_WC[:3, 3], dirs_W.shape)
    locations, ray_index, tri_index = mesh.ray.intersects_location(origins, dirs_W, multiple_hits=False)
    if len(locations) == 0:
        return empty
    p_C = (locations - X_WC[:3, 3]) @ X_WC[:3, :3]
    keep = (p_C[:, 2] >= z_range[0]) & (p_C[:, 2] <= z_range[1])
    if noise is not None:
        rng = rng if rng is not None else np.random.default_rng()
        normals = mesh.face_normals[tri_index]
        view = dirs_W[ray_index] / np.linalg.norm(dirs_W[ray_index], axis=1, keepdims=True)
        cos_incidence = np.abs(np.einsum("ij,ij->i", normals, view))
        keep &= cos_incidence > noise.grazing_cos
        keep &= rng.random(len(keep)) > noise.dropout
        z = p_C[:, 2]
        sigma = noise.sigma_a + noise.sigma_b * (z - 0.4) ** 2
        # Axial noise moves the point along its pixel's ray.
        p_C = p_C * ((z + rng.normal(0.0, 1.0, len(z)) * sigma) / z)[:, None]
    p_C = p_C[keep]
    pixels = np.stack([uu[ray_index[keep]], vv[ray_index[keep]]], axis=1)
    points_W = p_C @ X_WC[:3, :3].T + X_WC[:3, 3]
    return PartialView(points_W, p_C, pixels, X_WC)


def sample_viewpoint(rng: np.random.Generator, target: np.ndarray, distance=(0.5, 0.8),
                     elevation_deg=(10.0, 60.0), jitter: float = 0.01, roll_deg: float = 0.0) -> np.ndarray:
    """A camera pose on a spherical band around ``target``, looking (nearly) at it,
    rolled about its optical axis by up to +-``roll_deg`` (none by default)."""
    azimuth = rng.uniform(0, 2 * np.pi)
    elevation = np.deg2rad(rng.uniform(*elevation_deg))
    r = rng.uniform(*distance)
    eye = np.asarray(target, dtype=float) + r * np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    X = look_at(eye, np.asarray(target, dtype=float) + rng.normal(0, jitter, 3))
    if roll_deg > 0:
        X[:3, :3] = X[:3, :3] @ trimesh.transformations.rotation_matrix(
            np.deg2rad(rng.uniform(-roll_deg, roll_deg)), [0, 0, 1])[:3, :3]
    return X


def occlude_view(view: PartialView, rng: np.random.Generator, fraction: float) -> PartialView:
    """Drop the points behind an occluder that covers ``fraction`` of the view's pixels.

    The occluder is either an edge entering the image from a random direction
    (a nearer object, the gripper) or a band across it (a pole, a cable):
    pixels are projected on a random image direction and those past a quantile
    (edge), or between two quantiles (band), are removed."""
    if len(view.pixels) == 0 or fraction <= 0:
        return view
    angle = rng.uniform(0, 2 * np.pi)
    s = view.pixels @ np.array([np.cos(angle), np.sin(angle)])
    if rng.random() < 0.5:
        hidden = s >= np.quantile(s, 1.0 - fraction)
    else:
        start = rng.uniform(0.0, 1.0 - fraction)
        lo, hi = np.quantile(s, [start, start + fraction])
        hidden = (s >= lo) & (s <= hi)
    keep = ~hidden
    return PartialView(view.points_W[keep], view.points_C[keep], view.pixels[keep], view.X_WC)
