"""Reading point-cloud files as the CLI accepts them (see DESIGN.md, file conventions).

- ``.npy``: N x 3 float, metres, in the camera frame (z along the view).
- ``.npz``: ``points`` (N x 3) and ``X_WC`` (4 x 4 camera pose); points in the world.
- ``.ply``: a point cloud (or a mesh's vertices), camera frame like ``.npy`` --
  unless its header says otherwise: the ``.ply`` files this project writes carry
  ``comment usn_drake frame world`` and ``comment usn_drake X_WC <16 numbers>``
  (``ply_with_frame``), so a world-frame cloud is never read as a camera-frame one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usn_drake.geometry.grids import CloudError, check_cloud


@dataclass
class CloudFile:
    points: np.ndarray      # N x 3, in the cloud's own frame
    X_WC: np.ndarray        # 4 x 4: the camera in that frame (identity for camera-frame files)
    frame: str              # "camera" | "world"
    path: Path
    dropped: int            # non-finite rows removed


def read_cloud(path: str | Path) -> CloudFile:
    path = Path(path)
    if not path.is_file():
        raise CloudError(f"{path}: cloud file not found")
    suffix = path.suffix.lower()
    X_WC, frame = np.eye(4), "camera"
    try:
        if suffix == ".npy":
            raw = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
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
    raw = np.asarray(raw)
    points = check_cloud(raw, name=str(path))
    return CloudFile(points, X_WC, frame, path, int(len(raw.reshape(-1, 3)) - len(points)))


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
