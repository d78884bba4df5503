"""A planned grasp as a typed record: what the planner returns and the trial executes.

The planner closes each candidate on the mean shape (that fixes the palm pose
at contact, the closed joints and the contacts) and scores it on every sampled
shape (the per-sample epsilon and volume). ``Grasp`` carries those arrays;
``to_json``/``from_json`` convert at the edges (``grasps.json``), so no other
layer passes grasps around as dicts. The JSON keys, their order and the way
NaN volumes are written are those of the file format in DESIGN.md.

Construction checks what a wrong file would otherwise smuggle in (a palm pose
that is not a rigid transform, non-finite joints, mismatched sample counts)
and raises ``ValueError`` naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from usn_drake.grasping.closure import LINKS, START_BACK

JOINT_NAMES = ("spread", "f1_proximal", "f1_distal", "f2_proximal", "f2_distal", "f3_proximal", "f3_distal")

RIGID_TOL = 1e-6        # |R^T R - I| and |bottom row - [0 0 0 1]| allowed in a palm pose (JSON keeps 17 digits)
UNIT_TOL = 1e-6         # | |n| - 1 | allowed in a contact normal
SPREAD_TOL = 1e-9       # rad: spread vs joints[0], written from the same float


def _vector(value: Any, name: str, length: int | None = None, finite: bool = True,
            readonly: bool = False) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numbers ({exc})") from None
    if a.ndim != 1 or (length is not None and len(a) != length):
        want = f"{length} numbers" if length is not None else "a list of numbers"
        raise ValueError(f"{name} must be {want}, got shape {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    a.setflags(write=not readonly)
    return a


def _rigid(value: Any, name: str) -> np.ndarray:
    try:
        X = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 4x4 matrix of numbers ({exc})") from None
    if X.shape != (4, 4):
        raise ValueError(f"{name} must be 4x4, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{name} must be finite")
    R = X[:3, :3]
    if np.abs(X[3] - [0.0, 0.0, 0.0, 1.0]).max() > RIGID_TOL:
        raise ValueError(f"{name} must be a rigid transform (bottom row {X[3].tolist()}, not [0, 0, 0, 1])")
    if np.abs(R.T @ R - np.eye(3)).max() > RIGID_TOL or np.linalg.det(R) <= 0:
        raise ValueError(f"{name} must be a rigid transform (its rotation is not a proper rotation matrix)")
    return X


def _integer(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not float(value).is_integer():
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return int(value)


def _finite_float(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def _mean(a: np.ndarray) -> float:
    return float(a.mean()) if a.size else float("nan")


@dataclass(frozen=True)
class Contact:
    """Where one link of the closed hand touches the mean shape."""

    link: str              # one of closure.LINKS
    point: np.ndarray      # (3,) world
    normal: np.ndarray     # (3,) world, unit (outward from the shape)

    def __post_init__(self):
        if self.link not in LINKS:
            raise ValueError(f"contact link {self.link!r} is not one of {', '.join(LINKS)}")
        object.__setattr__(self, "point", _vector(self.point, "contact point", 3, readonly=True))
        normal = _vector(self.normal, "contact normal", 3, readonly=True)
        if abs(np.linalg.norm(normal) - 1.0) > UNIT_TOL:
            raise ValueError(f"contact normal must be a unit vector (|n| = {np.linalg.norm(normal):.6g})")
        object.__setattr__(self, "normal", normal)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Contact):
            return NotImplemented
        return self.link == other.link and np.array_equal(self.point, other.point) \
            and np.array_equal(self.normal, other.normal)

    def __hash__(self) -> int:
        return hash((self.link, self.point.tobytes(), self.normal.tobytes()))

    def to_json(self) -> dict:
        return {"link": self.link, "point": self.point.tolist(), "normal": self.normal.tolist()}


@dataclass(eq=False)
class Grasp:
    """One ranked grasp: the palm pose and joints closed on the mean shape, scored on every sample."""

    rank: int
    candidate: int
    X_WP: np.ndarray       # (4, 4) palm pose in the world at contact (palm +z = approach)
    spread: float
    joints: np.ndarray     # (7,) JOINT_NAMES order, closed on the mean shape
    contacts: list[Contact] = field(default_factory=list)
    epsilon: np.ndarray = field(default_factory=lambda: np.zeros(0))   # (S,) per sampled shape
    volume: np.ndarray = field(default_factory=lambda: np.zeros(0))    # (S,) per sampled shape (NaN: not computed)
    # (R,) Drake rollout scores on the first R sampled shapes (``planning.grasp_rollout``); empty: not tried
    rollout: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        self.rank = _integer(self.rank, "rank")
        self.candidate = _integer(self.candidate, "candidate")
        self.X_WP = _rigid(self.X_WP, "X_WP")
        self.spread = _finite_float(self.spread, "spread")
        self.joints = _vector(self.joints, "joints", len(JOINT_NAMES))
        if abs(self.joints[0] - self.spread) > SPREAD_TOL:
            raise ValueError(f"spread {self.spread} differs from joints[0] = {self.joints[0]}")
        self.contacts = list(self.contacts)
        if not all(isinstance(c, Contact) for c in self.contacts):
            raise ValueError("contacts must be Contact records")
        self.epsilon = _vector(self.epsilon, "epsilon")
        self.volume = _vector(self.volume, "volume", finite=False)
        if len(self.volume) != len(self.epsilon):
            raise ValueError(f"volume has {len(self.volume)} samples but epsilon has {len(self.epsilon)}")
        if np.isinf(self.volume).any():
            raise ValueError("volume must be finite or NaN (not computed)")
        self.rollout = _vector(self.rollout, "rollout")
        if len(self.rollout) > max(len(self.epsilon), 1):
            raise ValueError(f"rollout has {len(self.rollout)} scores but there are {len(self.epsilon)} samples")

    @property
    def mean_epsilon(self) -> float:
        """The ranking's score: epsilon averaged over the sampled shapes (NaN with no samples)."""
        return _mean(self.epsilon)

    @property
    def mean_rollout(self) -> float:
        """The Drake rollout score averaged over the shapes it was tried on (NaN: not tried)."""
        return _mean(self.rollout)

    @property
    def mean_volume(self) -> float:
        """Volume averaged over the sampled shapes; NaN where any was not computed."""
        return _mean(self.volume)

    def X_WP_start(self, back: float = START_BACK) -> np.ndarray:
        """The palm pose ``back`` metres behind the contact pose along the approach (palm +z)."""
        X = self.X_WP.copy()
        X[:3, 3] -= back * self.X_WP[:3, 2]
        return X

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Grasp):
            return NotImplemented
        return (self.rank, self.candidate, self.spread) == (other.rank, other.candidate, other.spread) \
            and np.array_equal(self.X_WP, other.X_WP) and np.array_equal(self.joints, other.joints) \
            and self.contacts == other.contacts and np.array_equal(self.epsilon, other.epsilon) \
            and np.array_equal(self.volume, other.volume, equal_nan=True) \
            and np.array_equal(self.rollout, other.rollout)

    __hash__ = None  # mutable

    def to_json(self) -> dict:
        """The grasps.json record (plain lists and floats; NaN volumes stay float NaN, as json writes them)."""
        return {
            "rank": self.rank, "candidate": self.candidate,
            "X_WP": self.X_WP.tolist(),
            "spread": self.spread,
            "joints": self.joints.tolist(),
            "joint_names": list(JOINT_NAMES),
            "contacts": [c.to_json() for c in self.contacts],
            "epsilon": self.epsilon.tolist(), "volume": self.volume.tolist(),
            "mean_epsilon": self.mean_epsilon, "mean_volume": self.mean_volume,
            "X_WP_start": self.X_WP_start().tolist(),
            **({"rollout": self.rollout.tolist(), "mean_rollout": self.mean_rollout} if len(self.rollout) else {}),
        }

    @classmethod
    def from_json(cls, d: Mapping) -> "Grasp":
        """The inverse of ``to_json``. Only ``X_WP`` and ``spread`` are required (a hand-written
        grasp): ``joints`` default to the open hand at that spread, ``rank`` and ``candidate``
        to 0 and -1, contacts and samples to none. Derived keys (means, ``X_WP_start``) are not read.
        Raises ``ValueError`` naming the field at fault."""
        if not isinstance(d, Mapping):
            raise ValueError(f"a grasp must be an object, got {type(d).__name__}")
        for key in ("X_WP", "spread"):
            if key not in d:
                raise ValueError(f"missing {key!r}")
        names = d.get("joint_names")
        if names is not None and list(names) != list(JOINT_NAMES):
            raise ValueError(f"joint_names must be {list(JOINT_NAMES)}, got {names!r}")
        spread = _finite_float(d["spread"], "spread")
        contacts = d.get("contacts", [])
        if not isinstance(contacts, list):
            raise ValueError("contacts must be a list")
        parsed = []
        for k, c in enumerate(contacts):
            if not isinstance(c, Mapping) or not {"link", "point", "normal"} <= set(c):
                raise ValueError(f"contacts[{k}] must have link, point and normal")
            try:
                parsed.append(Contact(str(c["link"]), c["point"], c["normal"]))
            except ValueError as exc:
                raise ValueError(f"contacts[{k}]: {exc}") from None
        epsilon = d.get("epsilon", [])
        volume = d.get("volume")
        if volume is None:
            volume = np.full(len(epsilon) if isinstance(epsilon, (list, tuple)) else 0, np.nan)
        # json reads NaN as float('nan'); None (null) would also mean "not computed".
        if isinstance(volume, (list, tuple)):
            volume = [np.nan if v is None else v for v in volume]
        return cls(rank=d.get("rank", 0), candidate=d.get("candidate", -1), X_WP=d["X_WP"], spread=spread,
                   joints=d.get("joints", [spread] + [0.0] * (len(JOINT_NAMES) - 1)), contacts=parsed,
                   epsilon=epsilon, volume=volume, rollout=d.get("rollout", []))
