"""Barrett BH8-282 kinematics read from the SDF file Drake loads (one source of truth).

Parses ``models/barrett/bh282.sdf`` with the standard library's XML parser:
link poses at zero configuration, revolute joints (axis, limits, parent and
child), the mimic coupling of finger 2's spread, collision boxes and
cylinders, and the ``bh_palm`` frame. Forward kinematics is batched numpy, in the palm frame.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

BARRETT_SDF = Path(__file__).resolve().parents[2] / "models" / "barrett" / "bh282.sdf"
FINGERS = (1, 2, 3)


def _pose_matrix(text: str | None) -> np.ndarray:
    values = [float(v) for v in (text or "").split()] or [0.0] * 6
    X = np.eye(4)
    X[:3, :3] = Rotation.from_euler("xyz", values[3:6]).as_matrix()
    X[:3, 3] = values[:3]
    return X


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    axis: np.ndarray        # in the child frame
    lower: float
    upper: float
    mimic_of: str | None = None


@dataclass(frozen=True)
class Box:
    link: str
    size: np.ndarray        # full extents
    X_LB: np.ndarray        # box centre pose in the link frame


@dataclass(frozen=True)
class Cylinder:
    link: str
    radius: float
    length: float           # along the cylinder's z
    X_LC: np.ndarray        # cylinder centre pose in the link frame


class BarrettHandModel:
    """Zero-configuration poses, joints and collision geometry (boxes, cylinders) of the hand, in the palm frame."""

    def __init__(self, sdf_path: Path = BARRETT_SDF):
        root = ET.parse(sdf_path).getroot()
        ns = {"drake": "http://drake.mit.edu"}
        model = root.find("model")
        raw: dict[str, tuple[str | None, np.ndarray]] = {}
        self.boxes: list[Box] = []
        self.cylinders: list[Cylinder] = []
        for link in model.findall("link"):
            pose = link.find("pose")
            raw[link.get("name")] = (pose.get("relative_to") if pose is not None else None,
                                     _pose_matrix(pose.text if pose is not None else None))
            for col in link.findall("collision"):
                box = col.find("geometry/box/size")
                if box is not None:
                    self.boxes.append(Box(link.get("name"), np.array([float(v) for v in box.text.split()]),
                                          _pose_matrix(col.findtext("pose"))))
                cylinder = col.find("geometry/cylinder")
                if cylinder is not None:
                    self.cylinders.append(Cylinder(link.get("name"), float(cylinder.findtext("radius")),
                                                   float(cylinder.findtext("length")),
                                                   _pose_matrix(col.findtext("pose"))))
        for frame in model.findall("frame"):
            pose = frame.find("pose")
            raw[frame.get("name")] = (pose.get("relative_to") or frame.get("attached_to"), _pose_matrix(pose.text))
        self.joints: dict[str, Joint] = {}
        for j in model.findall("joint"):
            mimic = j.find("drake:mimic", ns)
            self.joints[j.get("name")] = Joint(
                j.get("name"), j.findtext("parent"), j.findtext("child"),
                np.array([float(v) for v in j.findtext("axis/xyz").split()]),
                float(j.findtext("axis/limit/lower")), float(j.findtext("axis/limit/upper")),
                mimic.get("joint") if mimic is not None else None)

        def resolve(name: str) -> np.ndarray:  # pose in the model frame (= bh_base at zero)
            parent, X = raw[name]
            return X if parent is None else resolve(parent) @ X

        X_MP = resolve("bh_palm")
        X_PM = np.linalg.inv(X_MP)
        self.X_P0 = {name: X_PM @ resolve(name) for name in raw}   # zero-configuration poses in P
        self.parent_joint = {j.child: j for j in self.joints.values()}
        self.tip_frames = {f: f"bh_finger{f}_tip" for f in FINGERS}
        self.X_base_palm = X_MP  # palm in the hand's mount frame

    def link_chain(self, link: str) -> list[str]:
        """Links from the base to ``link`` (inclusive), following joint parents."""
        chain = [link]
        while chain[-1] in self.parent_joint:
            chain.append(self.parent_joint[chain[-1]].parent)
        return chain[::-1]

    def joint_limits(self, name: str) -> tuple[float, float]:
        j = self.joints[name]
        return j.lower, j.upper


@lru_cache(maxsize=1)
def default_hand() -> BarrettHandModel:
    return BarrettHandModel()


def rotation_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Batched 4x4 rotations about a fixed unit axis (angles of any shape)."""
    angle = np.asarray(angle, dtype=float)
    R = Rotation.from_rotvec(np.asarray(axis)[None] * angle.reshape(-1, 1)).as_matrix()
    X = np.zeros(angle.shape + (4, 4))
    X[..., :3, :3] = R.reshape(angle.shape + (3, 3))
    X[..., 3, 3] = 1.0
    return X


def finger_link_poses(hand: BarrettHandModel, finger: int, spread, proximal, distal) -> dict[str, np.ndarray]:
    """Poses in the palm frame of the finger's links (batched over the angle arrays)."""
    spread, proximal, distal = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (spread, proximal, distal)))
    f = f"bh_finger{finger}"
    angles = {f"{f}_spread": spread, f"{f}_proximal_joint": proximal, f"{f}_distal_joint": distal}
    out: dict[str, np.ndarray] = {}
    chain = hand.link_chain(f"{f}_distal")
    parent_zero = hand.X_P0[chain[0]]
    X_parent = np.broadcast_to(parent_zero, spread.shape + (4, 4))
    for link in chain[1:]:
        joint = hand.parent_joint[link]
        X_rel = np.linalg.inv(parent_zero) @ hand.X_P0[link]
        X = X_parent @ X_rel @ rotation_about(joint.axis, angles[joint.name])
        out[link] = X
        X_parent, parent_zero = X, hand.X_P0[link]
    out[f"{f}_tip"] = out[f"{f}_distal"] @ (np.linalg.inv(hand.X_P0[f"{f}_distal"]) @ hand.X_P0[f"{f}_tip"])
    return out
