"""Reading point-cloud files as the CLI accepts them (see DESIGN.md, file conventions).

- ``.npy``: N x 3 float, metres, in the camera frame (z along the view).
- ``.npz``: ``points`` (N x 3) and ``X_WC`` (4 x 4 camera pose); points in the world.
- ``.ply``: a point cloud (or a mesh's vertices), camera frame like ``.npy`` --
  unless its header says otherwise: the ``.ply`` files this project writes carry
  ``comment usn_drake frame world`` and ``comment usn_drake X_WC <16 numbers>``
  (``ply_with_frame``), so a world-frame cloud is never read as a camera-frame one.

Every file is checked before any work, so a wrong file fails with a message naming
it instead of giving a confident wrong answer: float coordinates (an integer cloud is
refused -- cast to metres it would collapse or be millimetres), rows either fully
finite or fully missing (a depth camera's invalid pixels; those are dropped), at least
``MIN_CLOUD_POINTS`` distinct points (Algorithm 1 on five points still ranks twenty
"robust" grasps), and an extent an object in a Barrett hand can have, in metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usn_drake.geometry.grids import CloudError, check_cloud

MIN_CLOUD_POINTS = 50      # distinct points; as the scenario's perception.min_points default
MIN_EXTENT = 0.005         # m: the largest side of the cloud's box; smaller is a speck, not an object
MAX_EXTENT = 0.5           # m: the BH8-282 spans ~0.3 m open; a larger cloud is a scene or in millimetres

NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGIC = b"PK"


@dataclass
class CloudFile:
    points: np.ndarray      # N x 3, in the cloud's own frame
    X_WC: np.ndarray        # 4 x 4: the camera in that frame (identity for camera-frame files)
    frame: str              # "camera" | "world"
    path: Path
    dropped: int            # non-finite rows removed


def read_cloud(path: str | Path) -> CloudFile:
    path = Path(path)
    if path.is_dir():
        raise CloudError(f"{path}: is a folder, not a cloud file")
    if not path.is_file():
        raise CloudError(f"{path}: cloud file not found")
    suffix = path.suffix.lower()
    X_WC, frame = np.eye(4), "camera"
    try:
        if suffix == ".npy":
            _check_magic(path, NPY_MAGIC, "NumPy .npy", "numpy.save")
            raw = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            _check_magic(path, ZIP_MAGIC, "NumPy .npz", "numpy.savez")
            with np.load(path, allow_pickle=False) as z:
                if "points" not in z:
                    raise CloudError(f"{path}: .npz needs a 'points' array (has {', '.join(z.files) or 'nothing'})")
                raw = z["points"]
                if "X_WC" in z:
                    X_WC, frame = np.asarray(z["X_WC"], dtype=float), "world"
        elif suffix == ".ply":
            import trimesh

            loaded = trimesh.load(path, process=False)
            raw = np.asarray(loaded.vertices)
            X_WC, frame = _ply_frame(path)
        else:
            raise CloudError(f"{path}: unknown cloud format {suffix!r} (use .npy, .npz or .ply)")
    except CloudError:
        raise
    except Exception as exc:
        raise CloudError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    if X_WC.shape != (4, 4) or not np.allclose(X_WC[3], [0, 0, 0, 1]) or not np.all(np.isfinite(X_WC)):
        raise CloudError(f"{path}: X_WC must be a 4x4 rigid transform")
    R = X_WC[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise CloudError(f"{path}: X_WC's rotation is not a proper rotation matrix")
    points, dropped = check_cloud_points(np.asarray(raw), str(path))
    return CloudFile(points, X_WC, frame, path, dropped)


def _check_magic(path: Path, magic: bytes, kind: str, writer: str) -> None:
    """A file that is not what its suffix says (often a text file renamed) is named as such,
    not reported as numpy's puzzling "pickled data"."""
    with open(path, "rb") as f:
        head = f.read(64)
    if head.startswith(magic):
        return
    text = head.decode("utf-8", errors="replace")
    if head and all(c.isprintable() or c in "\r\n\t" for c in text):
        first = text.splitlines()[0][:40] if text.strip() else ""
        raise CloudError(f"{path}: not a {kind} file but text (starts {first!r}); load it with numpy.loadtxt "
                         f"and save it with {writer}")
    raise CloudError(f"{path}: not a {kind} file (it does not start with the {kind} signature)")


def check_cloud_points(raw: np.ndarray, name: str) -> tuple[np.ndarray, int]:
    """(N x 3 float points, rows dropped as missing) of a cloud read from ``name``; CloudError otherwise."""
    if raw.dtype.kind in "iu":
        raise CloudError(f"{name}: integer coordinates (dtype {raw.dtype}); clouds are float metres -- if these "
                         "are millimetres, divide by 1000 and save as float")
    if raw.dtype.kind != "f":
        raise CloudError(f"{name}: coordinates must be floating-point metres, got dtype {raw.dtype}")
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise CloudError(f"{name}: expected an Nx3 array of points, got shape {raw.shape}")
    finite = np.isfinite(raw)
    partial = np.flatnonzero(finite.any(axis=1) & ~finite.all(axis=1))
    if len(partial):
        raise CloudError(f"{name}: row {partial[0]} is partly non-finite ({raw[partial[0]].tolist()}); a missing "
                         "point must be missing in all three coordinates")
    points = check_cloud(raw, name=name)
    distinct = len(np.unique(points, axis=0))
    if distinct < MIN_CLOUD_POINTS:
        raise CloudError(f"{name}: only {distinct} distinct finite points (of {len(raw)} rows); at least "
                         f"{MIN_CLOUD_POINTS} are needed to complete a shape")
    extent = float(np.max(points.max(axis=0) - points.min(axis=0)))
    if extent > MAX_EXTENT:
        mm = MIN_EXTENT <= extent / 1000 <= MAX_EXTENT
        hint = "it looks like millimetres: divide by 1000" if mm else "crop it to the object"
        raise CloudError(f"{name}: the cloud spans {extent:.3g} m, more than an object in the hand can "
                         f"({MAX_EXTENT} m); {hint}")
    if extent < MIN_EXTENT:
        raise CloudError(f"{name}: the cloud spans only {extent:.3g} m (less than {MIN_EXTENT} m); coordinates "
                         "must be metres")
    return points, int(len(raw) - len(points))


PLY_FRAME = b"comment usn_drake frame "
PLY_POSE = b"comment usn_drake X_WC "


def ply_with_frame(ply: bytes, frame: str, X_WC: np.ndarray) -> bytes:
    """A PLY file's bytes with the frame of its points and the camera pose in its header comments."""
    if frame not in ("world", "camera"):
        raise ValueError(f"frame must be 'world' or 'camera', got {frame!r}")
    first = ply.index(b"\n", ply.index(b"format")) + 1       # after the "format ..." line
    pose = " ".join(repr(float(v)) for v in np.asarray(X_WC, float).ravel()).encode()
    return ply[:first] + PLY_FRAME + frame.encode() + b"\n" + PLY_POSE + pose + b"\n" + ply[first:]


def _ply_frame(path: Path) -> tuple[np.ndarray, str]:
    """(X_WC, frame) from a PLY header's usn_drake comments; a PLY without them is camera frame."""
    with open(path, "rb") as f:
        header = f.read(4096)
    header = header[: header.find(b"end_header")] if b"end_header" in header else header
    X_WC, frame = np.eye(4), "camera"
    for line in header.splitlines():
        if line.startswith(PLY_FRAME):
            frame = line[len(PLY_FRAME):].decode(errors="replace").strip()
            if frame not in ("world", "camera"):
                raise CloudError(f"{path}: header says frame {frame!r} (expected world or camera)")
        elif line.startswith(PLY_POSE):
            try:
                X_WC = np.array([float(v) for v in line[len(PLY_POSE):].split()]).reshape(4, 4)
            except ValueError:
                raise CloudError(f"{path}: header's X_WC is not 16 numbers") from None
    if frame == "camera":
        X_WC = np.eye(4)     # camera-frame points: the camera is the frame itself
    return X_WC, frame


def mesh_problem(mesh) -> str | None:
    """Why a trimesh cannot stand for an object in metres (None: it can): no faces, an extent
    outside [MIN_EXTENT, MAX_EXTENT] (a millimetre mesh is 1000x too big: an 80 m object of
    3.8e8 kg, and a signed-distance grid of hundreds of GiB), or not watertight (no inside)."""
    if len(getattr(mesh, "faces", ())) == 0:
        return "has no faces"
    extent = float(np.max(mesh.extents))
    if not np.isfinite(extent):
        return "has non-finite vertices"
    if extent > MAX_EXTENT:
        hint = "; it looks like millimetres: scale it by 0.001" if MIN_EXTENT <= extent / 1000 <= MAX_EXTENT else ""
        return f"spans {extent:.3g} m, more than an object in the hand can ({MAX_EXTENT} m){hint}"
    if extent < MIN_EXTENT:
        return f"spans only {extent:.3g} m (less than {MIN_EXTENT} m); vertices must be in metres"
    if not mesh.is_watertight:
        return "is not watertight (it has holes, so no inside to close the hand on); close or repair it"
    return None
