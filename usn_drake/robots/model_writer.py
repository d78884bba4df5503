"""Writes ``models/panda/panda.sdf`` and ``models/barrett/bh282.sdf``.

The model files are generated from the parameter modules so that the numbers
live in one place; the generated files are committed (Drake and users load the
files, not this module) and a test checks they are up to date.

    python -m usn_drake.robots.model_writer      # rewrite both files
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from scipy.spatial.transform import Rotation

from usn_drake.fileio import write_atomically
from usn_drake.robots import barrett as bh
from usn_drake.robots import panda

REPO_ROOT = Path(__file__).resolve().parents[2]
PANDA_SDF = REPO_ROOT / "models" / "panda" / "panda.sdf"
BARRETT_SDF = REPO_ROOT / "models" / "barrett" / "bh282.sdf"

PANDA_WHITE = "0.92 0.92 0.92 1"
PANDA_GREY = "0.35 0.35 0.38 1"
BARRETT_BLACK = "0.12 0.12 0.13 1"
BARRETT_SILVER = "0.65 0.66 0.68 1"


def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _pose(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), relative_to: str | None = None) -> str:
    rel = f" relative_to={quoteattr(relative_to)}" if relative_to else ""
    return f"<pose{rel}>{_fmt(xyz)} {_fmt(rpy)}</pose>"


def _rpy_aligning_z(direction: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw (SDFormat's fixed-axis X-Y-Z) turning +z onto ``direction``."""
    direction = direction / np.linalg.norm(direction)
    rotation, _ = Rotation.align_vectors([direction], [[0.0, 0.0, 1.0]])
    with warnings.catch_warnings():
        # At pitch = ±90° roll and yaw are not unique; scipy's choice is still exact.
        warnings.simplefilter("ignore", UserWarning)
        return rotation.as_euler("xyz")


@dataclass(frozen=True)
class Shape:
    """A primitive placed in a link frame; used for both visual and collision."""

    kind: str  # "box" | "capsule" | "cylinder" | "sphere"
    size: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def geometry_xml(self) -> str:
        if self.kind == "box":
            return f"<box><size>{_fmt(self.size)}</size></box>"
        if self.kind in ("capsule", "cylinder"):
            r, length = self.size
            return f"<{self.kind}><radius>{r:.9g}</radius><length>{length:.9g}</length></{self.kind}>"
        if self.kind == "sphere":
            return f"<sphere><radius>{self.size[0]:.9g}</radius></sphere>"
        raise ValueError(f"unknown shape kind {self.kind!r}")


def _segment(start, end, radius: float) -> Shape:
    """A capsule enveloping the segment start -> end."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = float(np.linalg.norm(end - start))
    centre = (start + end) / 2
    if length < 1e-9:
        return Shape("sphere", (radius,), tuple(centre))
    return Shape("capsule", (radius, length), tuple(centre), tuple(_rpy_aligning_z(end - start)))


def _inertial_xml(mass: float, com, inertia6) -> str:
    ixx, ixy, ixz, iyy, iyz, izz = inertia6
    return (
        f"<inertial>{_pose(com)}<mass>{mass:.9g}</mass><inertia>"
        f"<ixx>{ixx:.9g}</ixx><ixy>{ixy:.9g}</ixy><ixz>{ixz:.9g}</ixz>"
        f"<iyy>{iyy:.9g}</iyy><iyz>{iyz:.9g}</iyz><izz>{izz:.9g}</izz>"
        f"</inertia></inertial>"
    )


def _box_inertia(mass: float, size) -> tuple[float, ...]:
    x, y, z = size
    return (mass * (y * y + z * z) / 12, 0.0, 0.0, mass * (x * x + z * z) / 12, 0.0,
            mass * (x * x + y * y) / 12)


def _shapes_xml(link: str, shapes: list[Shape], colour: str, proximity: str) -> str:
    parts = []
    for i, s in enumerate(shapes):
        pose = _pose(s.xyz, s.rpy)
        geom = s.geometry_xml()
        parts.append(
            f'<visual name="{link}_visual_{i}">{pose}<geometry>{geom}</geometry>'
            f"<material><diffuse>{colour}</diffuse></material></visual>"
        )
        parts.append(
            f'<collision name="{link}_collision_{i}">{pose}<geometry>{geom}</geometry>'
            f"{proximity}</collision>"
        )
    return "\n    ".join(parts)


def _proximity(mu: float, hydroelastic: bool) -> str:
    # The resolution hint only matters for curved shapes (the adapter cylinder).
    hydro = ("<drake:rigid_hydroelastic/><drake:mesh_resolution_hint>0.01</drake:mesh_resolution_hint>"
             if hydroelastic else "")
    return (f"<drake:proximity_properties>{hydro}<drake:mu_dynamic>{mu}</drake:mu_dynamic>"
            f"<drake:mu_static>{mu}</drake:mu_static></drake:proximity_properties>")


def _filter_group(name: str, members: list[str]) -> str:
    body = "".join(f"<drake:member>{m}</drake:member>" for m in members)
    return (f'<drake:collision_filter_group name="{name}">{body}'
            f"<drake:ignored_collision_filter_group>{name}</drake:ignored_collision_filter_group>"
            f"</drake:collision_filter_group>")


def _next_origin(j: panda.DHJoint) -> np.ndarray:
    """Origin of frame i+1 expressed in frame i (where the next joint sits)."""
    return np.array([j.a, -j.d * np.sin(j.alpha), j.d * np.cos(j.alpha)])


def panda_link_shapes() -> list[list[Shape]]:
    """Capsules enveloping each Panda link (link0..link7), in link frames."""
    nxt = [_next_origin(j) for j in panda.PANDA_DH[1:]] + [_next_origin(panda.PANDA_FLANGE)]
    return [
        [Shape("cylinder", (0.075, 0.14), (0.0, 0.0, 0.07)),
         Shape("box", (0.12, 0.12, 0.1), (-0.07, 0.0, 0.05))],
        [_segment((0, 0, -0.19), (0, 0, -0.04), 0.065), _segment((0, -0.06, 0), (0, 0.06, 0), 0.065)],
        [_segment((0, 0, -0.06), (0, 0, 0.06), 0.065), _segment((0, 0, 0), nxt[1] * 0.6, 0.06)],
        [_segment((0, 0, -0.15), (0, 0, 0.0), 0.06), _segment((0, 0, 0), nxt[2], 0.055)],
        [_segment((0, 0, -0.055), (0, 0, 0.055), 0.06), _segment((0, 0, 0), (-0.0825, 0.1, 0), 0.055)],
        [_segment((0, 0, -0.28), (0, 0, -0.12), 0.05), _segment((0, 0.08, -0.11), (0, 0.0, -0.02), 0.045),
         _segment((0, -0.05, 0), (0, 0.05, 0), 0.05)],
        [_segment((0, 0, -0.04), (0, 0, 0.03), 0.05), _segment((0, 0, 0), nxt[5], 0.045)],
        [_segment((0, 0, -0.02), (0, 0, nxt[6][2] - 0.01), 0.045)],
    ]


def panda_sdf() -> str:
    shapes = panda_link_shapes()
    prox = _proximity(0.8, hydroelastic=False)
    links, joints = [], []
    base_inertial = _inertial_xml(panda.PANDA_BASE_INERTIA.mass, panda.PANDA_BASE_INERTIA.com,
                                  panda.PANDA_BASE_INERTIA.inertia)
    links.append(f'<link name="panda_link0">\n    {base_inertial}\n    '
                 f"{_shapes_xml('panda_link0', shapes[0], PANDA_WHITE, prox)}\n  </link>")
    for i, (dh, lim, inert) in enumerate(zip(panda.PANDA_DH, panda.PANDA_LIMITS, panda.PANDA_INERTIA), 1):
        colour = PANDA_GREY if i == 7 else PANDA_WHITE
        xyz = (dh.a, -dh.d * np.sin(dh.alpha), dh.d * np.cos(dh.alpha))
        links.append(
            f'<link name="panda_link{i}">\n    {_pose(xyz, (dh.alpha, 0, 0), f"panda_link{i - 1}")}\n    '
            f"{_inertial_xml(inert.mass, inert.com, inert.inertia)}\n    "
            f"{_shapes_xml(f'panda_link{i}', shapes[i], colour, prox)}\n  </link>"
        )
        joints.append(
            f'<joint name="panda_joint{i}" type="revolute"><parent>panda_link{i - 1}</parent>'
            f"<child>panda_link{i}</child><axis><xyz>0 0 1</xyz><limit><lower>{lim.lower}</lower>"
            f"<upper>{lim.upper}</upper><effort>{lim.effort}</effort><velocity>{lim.velocity}</velocity>"
            f"</limit><dynamics><damping>0.1</damping></dynamics></axis></joint>"
        )
    flange = panda.PANDA_FLANGE
    frame = (f'<frame name="panda_flange" attached_to="panda_link7">'
             f"{_pose((0, 0, flange.d), (0, 0, 0), 'panda_link7')}</frame>")
    members = [f"panda_link{i}" for i in range(8)]
    return _document("panda", "\n  ".join(links + joints + [frame, _filter_group("panda_self", members)]),
                     "Franka Emika Panda generated by usn_drake.robots.model_writer from "
                     "Franka's modified-DH table, datasheet limits and Gaz et al. 2019 inertias.")


def _finger_link(name: str, pose: str, length: float, width: float, thick: float, mass: float,
                 colour: str, prox: str) -> str:
    size = (length, width, thick)
    shape = Shape("box", size, (length / 2, 0.0, 0.0))
    return (f'<link name="{name}">\n    {pose}\n    '
            f"{_inertial_xml(mass, (length / 2, 0, 0), _box_inertia(mass, size))}\n    "
            f"{_shapes_xml(name, [shape], colour, prox)}\n  </link>")


def _revolute(name: str, parent: str, child: str, axis, lower: float, upper: float,
              effort: float, velocity: float, extra: str = "") -> str:
    return (f'<joint name="{name}" type="revolute"><parent>{parent}</parent><child>{child}</child>'
            f"<axis><xyz>{_fmt(axis)}</xyz><limit><lower>{lower:.9g}</lower><upper>{upper:.9g}</upper>"
            f"<effort>{effort}</effort><velocity>{velocity}</velocity></limit>"
            f"<dynamics><damping>0.05</damping></dynamics></axis>{extra}</joint>")


def barrett_sdf() -> str:
    prox = _proximity(1.0, hydroelastic=True)
    palm_z = bh.ADAPTER_THICKNESS + bh.PALM_HEIGHT
    palm_size = (0.09, 0.11, bh.PALM_HEIGHT)
    base_shapes = [
        Shape("cylinder", (0.042, bh.ADAPTER_THICKNESS), (0, 0, bh.ADAPTER_THICKNESS / 2)),
        Shape("box", palm_size, (0, 0, bh.ADAPTER_THICKNESS + bh.PALM_HEIGHT / 2)),
        # The thumb's fixed housing: the same profile as the knuckles of fingers 1 and 2, standing
        # THUMB_HOUSING[2] / 2 proud of the palm face between the palm centre and the thumb's joint.
        Shape("box", bh.THUMB_HOUSING, (0, bh.KNUCKLE_TO_PROXIMAL / 2, palm_z)),
    ]
    parts = [
        f'<link name="bh_base">\n    '
        f"{_inertial_xml(bh.PALM_MASS, (0, 0, palm_z - bh.PALM_HEIGHT / 2), _box_inertia(bh.PALM_MASS, palm_size))}"
        f"\n    {_shapes_xml('bh_base', base_shapes[:1], BARRETT_SILVER, prox)}"
        f"\n    {_shapes_xml('bh_palm', base_shapes[1:], BARRETT_BLACK, prox)}\n  </link>",
        f'<frame name="bh_palm" attached_to="bh_base">{_pose((0, 0, palm_z), (0, 0, 0), "bh_base")}</frame>',
    ]
    members = ["bh_base"]
    lo_s, hi_s = bh.SPREAD_RANGE
    for finger in bh.FINGERS:
        base = bh.FINGER_BASES[finger]
        f = f"bh_finger{finger}"
        if base.spread_sign != 0:
            knuckle = f"{f}_knuckle"
            parts.append(_finger_link(
                knuckle, _pose((base.x, base.y, 0), (0, 0, base.heading), "bh_palm"),
                bh.KNUCKLE_SIZE[0], bh.KNUCKLE_SIZE[1], bh.KNUCKLE_SIZE[2], bh.KNUCKLE_MASS, BARRETT_SILVER, prox))
            mimic = ('<drake:mimic joint="bh_finger1_spread" multiplier="1" offset="0"/>'
                     if finger == 2 else "")
            parts.append(_revolute(f"{f}_spread", "bh_base", knuckle, (0, 0, base.spread_sign),
                                   lo_s, hi_s, 0 if finger == 2 else 2.0, 1.0, mimic))
            members.append(knuckle)
            prox_parent, prox_pose = knuckle, _pose((bh.KNUCKLE_TO_PROXIMAL, 0, 0), (0, 0, 0), knuckle)
        else:
            r = bh.KNUCKLE_TO_PROXIMAL
            prox_parent = "bh_base"
            prox_pose = _pose((r * np.cos(base.heading), r * np.sin(base.heading), 0),
                              (0, 0, base.heading), "bh_palm")
        proximal, distal = f"{f}_proximal", f"{f}_distal"
        parts.append(_finger_link(proximal, prox_pose, bh.PROXIMAL_LENGTH, 0.025, 0.02,
                                  bh.PROXIMAL_MASS, BARRETT_BLACK, prox))
        parts.append(_revolute(f"{f}_proximal_joint", prox_parent, proximal, (0, -1, 0),
                               *bh.PROXIMAL_RANGE, 5.0, 2.0))
        parts.append(_finger_link(distal, _pose((bh.PROXIMAL_LENGTH, 0, 0), (0, 0, 0), proximal),
                                  bh.DISTAL_LENGTH, 0.022, 0.016, bh.DISTAL_MASS, BARRETT_BLACK, prox))
        parts.append(_revolute(f"{f}_distal_joint", proximal, distal, (0, -1, 0),
                               *bh.DISTAL_RANGE, 2.5, 2.0))
        parts.append(f'<frame name="{f}_tip" attached_to="{distal}">'
                     f"{_pose((bh.DISTAL_LENGTH, 0, 0), (0, 0, 0), distal)}</frame>")
        members += [proximal, distal]
    parts.append(_filter_group("bh_self", members))
    return _document("barrett_bh282", "\n  ".join(parts),
                     "Barrett BH8-282 generated by usn_drake.robots.model_writer from "
                     "usn_drake.robots.barrett; palm frame bh_palm has +z along the approach.")


def _document(name: str, body: str, comment: str) -> str:
    return (f'<?xml version="1.0"?>\n<!-- {comment} Do not edit by hand. -->\n'
            f'<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n<model name="{name}">\n  '
            f"{body}\n</model>\n</sdf>\n")


def main() -> None:
    write_atomically(PANDA_SDF, panda_sdf())
    write_atomically(BARRETT_SDF, barrett_sdf())
    print(f"wrote {PANDA_SDF} and {BARRETT_SDF}")


if __name__ == "__main__":
    main()
