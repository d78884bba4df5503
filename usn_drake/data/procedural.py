"""Procedural household-like objects: parametric families of watertight meshes.

Every shape is drawn from a seed, sized 4-25 cm in its largest dimension and no
wider than about 12 cm across its narrowest horizontal span, so that an open
Barrett hand (about 30 cm span) can close on it. Composites are joined with a
real boolean union (manifold3d), so they stay watertight. Each mesh is
re-centred on its footprint (x-y centre at the origin, bottom at z = 0).

The families cover what the station meets and a compact-shape network gets
wrong: thin plates and flat boxes, long tubes (hollow) and sticks,
wedges, L and T profiles, cups, bowls and boxes with real walls and openings,
mugs with handles, random unions of primitives, flattened bottles. Walls are
at least 4 mm thick: thinner ones fall between the voxel centres of a 40^3 grid
around a 12 cm object (3-4 mm voxels) and the target would lose them.

New families are appended to ``FAMILIES``: a family's random stream is keyed
by its index there, so appending keeps every older family's shapes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import trimesh

from usn_drake.data.ycb import centre_on_footprint

SECTIONS = 40


def _revolve(profile_rz: list[tuple[float, float]]) -> trimesh.Trimesh:
    """Solid of revolution of an (r, z) profile running from the axis back to the axis."""
    return trimesh.creation.revolve(np.asarray(profile_rz, dtype=float), sections=SECTIONS)


def _union(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.union(parts, engine="manifold")


def _difference(a: trimesh.Trimesh, b: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.boolean.difference([a, b], engine="manifold")


def box(rng):
    return trimesh.creation.box(extents=[rng.uniform(0.025, 0.12), rng.uniform(0.025, 0.12), rng.uniform(0.03, 0.24)])


def can(rng):
    return trimesh.creation.cylinder(radius=rng.uniform(0.018, 0.058), height=rng.uniform(0.03, 0.23),
                                     sections=SECTIONS)


def bottle(rng):
    r, h = rng.uniform(0.025, 0.05), rng.uniform(0.14, 0.25)
    shoulder, neck_r = rng.uniform(0.55, 0.75) * h, rng.uniform(0.3, 0.45) * r
    return _revolve([(0, 0), (r, 0), (r, shoulder), (neck_r, shoulder + 0.12 * h), (neck_r, h), (0, h)])


def mug(rng):
    r, h, wall = rng.uniform(0.035, 0.05), rng.uniform(0.07, 0.12), rng.uniform(0.004, 0.007)
    outer = trimesh.creation.cylinder(radius=r, height=h, sections=SECTIONS)
    inner = trimesh.creation.cylinder(radius=r - wall, height=h, sections=SECTIONS)
    inner.apply_translation([0, 0, wall + 0.001])
    cup = _difference(outer, inner)
    t = rng.uniform(0.008, 0.012)
    reach = rng.uniform(0.025, 0.035)
    handle = _union([
        trimesh.creation.box([reach, t, t], trimesh.transformations.translation_matrix([r + reach / 2 - 0.002, 0, 0.3 * h])),
        trimesh.creation.box([reach, t, t], trimesh.transformations.translation_matrix([r + reach / 2 - 0.002, 0, -0.3 * h])),
        trimesh.creation.box([t, t, 0.6 * h + t], trimesh.transformations.translation_matrix([r + reach - t / 2, 0, 0])),
    ])
    return _union([cup, handle])


def bowl(rng):
    r, h, wall = rng.uniform(0.06, 0.1), rng.uniform(0.04, 0.07), rng.uniform(0.005, 0.008)
    foot = 0.45 * r
    outer = [(0, 0), (foot, 0), (0.8 * r, 0.5 * h), (r, h)]
    inner = [(r - wall, h), (0.8 * r - wall, 0.5 * h + wall / 2), (foot - wall, wall), (0, wall)]
    return _revolve(outer + inner)


def cone(rng):
    r, h = rng.uniform(0.03, 0.06), rng.uniform(0.06, 0.18)
    top = rng.uniform(0.0, 0.5) * r
    return _revolve([(0, 0), (r, 0), (max(top, 1e-3), h), (0, h)])


def ellipsoid(rng):
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    mesh.apply_scale([rng.uniform(0.02, 0.06), rng.uniform(0.015, 0.06), rng.uniform(0.02, 0.11)])
    return mesh


def torus(rng):
    major = rng.uniform(0.035, 0.06)
    return trimesh.creation.torus(major_radius=major, minor_radius=rng.uniform(0.012, 0.45 * major),
                                  major_sections=SECTIONS, minor_sections=16)


def capsule(rng):
    mesh = trimesh.creation.capsule(height=rng.uniform(0.03, 0.18), radius=rng.uniform(0.012, 0.045),
                                    count=[SECTIONS, SECTIONS // 2])
    if rng.random() < 0.5:  # lying on its side
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return mesh


def superquadric(rng):
    """Marching cubes of |x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) <= 1."""
    from skimage import measure

    a, b, c = rng.uniform(0.015, 0.06), rng.uniform(0.02, 0.06), rng.uniform(0.02, 0.11)
    e1, e2 = rng.uniform(0.2, 1.2), rng.uniform(0.2, 1.2)
    n = 48
    xs = np.linspace(-1.1, 1.1, n)
    x, y, z = np.meshgrid(xs, xs, xs, indexing="ij")
    f = (np.abs(x) ** (2 / e2) + np.abs(y) ** (2 / e2)) ** (e2 / e1) + np.abs(z) ** (2 / e1)
    verts, faces, _, _ = measure.marching_cubes(np.pad(f, 1, constant_values=10.0), level=1.0)
    verts = (verts - 1) * (xs[1] - xs[0]) - 1.1
    mesh = trimesh.Trimesh(verts * [a, b, c], faces[:, ::-1])
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def hammer(rng):
    length, r = rng.uniform(0.16, 0.22), rng.uniform(0.01, 0.016)
    handle = trimesh.creation.cylinder(radius=r, height=length, sections=24)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    head = trimesh.creation.box([rng.uniform(0.025, 0.04), rng.uniform(0.08, 0.12), rng.uniform(0.025, 0.04)])
    head.apply_translation([length / 2, 0, 0])
    return _union([handle, head])


def spray_bottle(rng):
    r, h = rng.uniform(0.03, 0.045), rng.uniform(0.14, 0.2)
    body = _revolve([(0, 0), (r, 0), (r, 0.7 * h), (0.45 * r, 0.8 * h), (0.45 * r, h), (0, h)])
    head = trimesh.creation.box([rng.uniform(0.05, 0.07), 0.03, 0.035])
    head.apply_translation([0.015, 0, h + 0.012])
    trigger = trimesh.creation.box([0.012, 0.018, 0.04])
    trigger.apply_translation([0.035, 0, h - 0.015])
    return _union([body, head, trigger])


def bracket(rng):
    t, w = rng.uniform(0.01, 0.02), rng.uniform(0.03, 0.06)
    a, b = rng.uniform(0.06, 0.14), rng.uniform(0.06, 0.14)
    base = trimesh.creation.box([a, w, t], trimesh.transformations.translation_matrix([a / 2, 0, t / 2]))
    upright = trimesh.creation.box([t, w, b], trimesh.transformations.translation_matrix([t / 2, 0, b / 2]))
    return _union([base, upright])


def _lay_down(mesh: trimesh.Trimesh, rng: np.random.Generator, p_side: float) -> trimesh.Trimesh:
    """With probability ``p_side`` turn the shape onto its side (its z axis horizontal)."""
    if rng.random() < p_side:
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return mesh


def _box_at(extents, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


def plate(rng):
    """A thin plate (a tile, a book, a cutting board): lying flat or standing on an edge."""
    mesh = trimesh.creation.box(extents=[rng.uniform(0.06, 0.22), rng.uniform(0.04, 0.14), rng.uniform(0.005, 0.02)])
    return _lay_down(mesh, rng, 0.35)


def flat_box(rng):
    """Boxes of strong aspect ratio (cereal, toothpaste, tea boxes), standing or lying."""
    thin, mid, long = sorted([rng.uniform(0.015, 0.05), rng.uniform(0.04, 0.11), rng.uniform(0.1, 0.24)])
    mesh = trimesh.creation.box(extents=[mid, thin, long])
    return _lay_down(mesh, rng, 0.5)


def tube(rng):
    """A hollow tube (pipe, paper roll) with a real wall, lying down or standing."""
    r, length = rng.uniform(0.012, 0.045), rng.uniform(0.06, 0.24)
    wall = rng.uniform(0.004, min(0.012, 0.5 * r))
    outer = trimesh.creation.cylinder(radius=r, height=length, sections=SECTIONS)
    inner = trimesh.creation.cylinder(radius=r - wall, height=length + 0.01, sections=SECTIONS)
    return _lay_down(_difference(outer, inner), rng, 0.7)


def stick(rng):
    """A long thin bar or rod (a marker, a spatula handle, a wooden slat), mostly lying."""
    length = rng.uniform(0.1, 0.25)
    if rng.random() < 0.5:
        mesh = trimesh.creation.cylinder(radius=rng.uniform(0.006, 0.016), height=length, sections=24)
    else:
        mesh = trimesh.creation.box(extents=[rng.uniform(0.01, 0.035), rng.uniform(0.008, 0.025), length])
    return _lay_down(mesh, rng, 0.85)


def wedge(rng):
    """A triangular prism (a door stop, a cheese wedge) on one of its faces."""
    base, height, depth = rng.uniform(0.04, 0.16), rng.uniform(0.02, 0.1), rng.uniform(0.03, 0.12)
    apex = rng.uniform(0.0, 1.0) * base
    tri = np.array([[0.0, 0.0], [base, 0.0], [apex, height]])
    pts = np.array([[x, y, z] for x, z in tri for y in (0.0, depth)])
    mesh = trimesh.convex.convex_hull(pts)
    if rng.random() < 0.3:  # lying on a triangular face
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return mesh


def l_profile(rng):
    """An extruded L (angle iron, a corner guard), lying along its length or standing."""
    t = rng.uniform(0.004, 0.015)
    a, b, length = rng.uniform(0.02, 0.08), rng.uniform(0.02, 0.08), rng.uniform(0.06, 0.24)
    leg_a = _box_at([a, length, t], [a / 2, 0, t / 2])
    leg_b = _box_at([t, length, b], [t / 2, 0, b / 2])
    mesh = _union([leg_a, leg_b])
    if rng.random() < 0.3:  # standing on its end
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return mesh


def t_profile(rng):
    """An extruded T (a rail, a T-bar) lying on its flange, web up, or on its side."""
    t = rng.uniform(0.005, 0.015)
    flange, web, length = rng.uniform(0.03, 0.09), rng.uniform(0.02, 0.07), rng.uniform(0.06, 0.22)
    mesh = _union([_box_at([flange, length, t], [0, 0, t / 2]), _box_at([t, length, web], [0, 0, t + web / 2 - 0.001])])
    if rng.random() < 0.3:
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    return mesh


def cup(rng):
    """A tapered cup or glass with a real wall and an open top (no handle)."""
    r0, h = rng.uniform(0.022, 0.045), rng.uniform(0.05, 0.15)
    r1 = r0 * rng.uniform(1.0, 1.45)
    wall = rng.uniform(0.004, 0.007)
    outer = [(0, 0), (r0, 0), (r1, h)]
    inner = [(r1 - wall, h), (r0 - wall, wall), (0, wall)]
    return _revolve(outer + inner)


def open_box(rng):
    """A box with its top open (a tray, a drawer, a carton) and real walls."""
    a, b, h = rng.uniform(0.05, 0.2), rng.uniform(0.04, 0.12), rng.uniform(0.025, 0.12)
    wall = rng.uniform(0.004, 0.01)
    outer = _box_at([a, b, h], [0, 0, h / 2])
    inner = _box_at([a - 2 * wall, b - 2 * wall, h], [0, 0, wall + h / 2])
    return _difference(outer, inner)


def mug_round(rng):
    """A mug with a curved (torus) handle; the cavity is cut after the union, so the
    handle never pokes into it."""
    r, h, wall = rng.uniform(0.03, 0.05), rng.uniform(0.07, 0.12), rng.uniform(0.004, 0.007)
    body = trimesh.creation.cylinder(radius=r, height=h, sections=SECTIONS)
    handle_r = rng.uniform(0.3, 0.42) * h
    handle = trimesh.creation.torus(major_radius=handle_r, minor_radius=rng.uniform(0.005, 0.008),
                                    major_sections=32, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([r + rng.uniform(0.0, 0.4) * handle_r, 0, 0])
    cavity = trimesh.creation.cylinder(radius=r - wall, height=h, sections=SECTIONS)
    cavity.apply_translation([0, 0, wall + 0.001])
    return _difference(_union([body, handle]), cavity)


def union_blob(rng):
    """A random boolean union of 2-4 primitives (boxes, cylinders, spheres, capsules),
    each placed to overlap the last: toys, tools, appliances' rough shapes."""
    parts = []
    anchor = np.zeros(3)
    for _ in range(int(rng.integers(2, 5))):
        kind = rng.integers(0, 4)
        size = rng.uniform(0.015, 0.06, 3)
        if kind == 0:
            part = trimesh.creation.box(extents=2 * size)
        elif kind == 1:
            part = trimesh.creation.cylinder(radius=size[0], height=2 * size[2], sections=24)
        elif kind == 2:
            part = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
            part.apply_scale(size)
        else:
            part = trimesh.creation.capsule(height=2 * size[2], radius=size[0] * 0.8, count=[24, 12])
        rotation = trimesh.transformations.random_rotation_matrix(rng.random(3))
        part.apply_transform(rotation)
        # The new part's centre lies inside the previous one's half-size: always joined.
        centre = anchor + rng.uniform(-1, 1, 3) * 0.5 * float(size.min())
        part.apply_translation(centre)
        parts.append(part)
        anchor = centre
    return _union(parts)


def shampoo(rng):
    """A flattened bottle (shampoo, toothpaste tube standing): a bottle of elliptical section."""
    r, h = rng.uniform(0.03, 0.05), rng.uniform(0.1, 0.22)
    shoulder, neck_r = rng.uniform(0.7, 0.85) * h, rng.uniform(0.25, 0.4) * r
    mesh = _revolve([(0, 0), (r, 0), (r, shoulder), (neck_r, shoulder + 0.08 * h), (neck_r, h), (0, h)])
    mesh.apply_scale([1.0, rng.uniform(0.3, 0.55), 1.0])
    return _lay_down(mesh, rng, 0.25)


FAMILIES: dict[str, Callable[[np.random.Generator], trimesh.Trimesh]] = {
    "box": box, "can": can, "bottle": bottle, "mug": mug, "bowl": bowl, "cone": cone,
    "ellipsoid": ellipsoid, "torus": torus, "capsule": capsule, "superquadric": superquadric,
    "hammer": hammer, "spray_bottle": spray_bottle, "bracket": bracket,
    # Thin, long, angular and hollow shapes (appended: see the module docstring).
    "plate": plate, "flat_box": flat_box, "tube": tube, "stick": stick, "wedge": wedge, "l_profile": l_profile,
    "t_profile": t_profile, "cup": cup, "open_box": open_box, "mug_round": mug_round, "union_blob": union_blob,
    "shampoo": shampoo,
}
# Families the network never sees in training: the holdout-model split tests
# generalisation to new kinds of shapes, not just new sizes. Each has relatives
# in training (bracket: l_profile; t_profile: l_profile and plate; spray_bottle
# and shampoo: bottle and flat_box) but is a shape of its own.
HOLDOUT_FAMILIES = ("spray_bottle", "bracket", "t_profile", "shampoo")
# Largest dimension of every procedural shape (metres): a Barrett hand's range.
MIN_SIZE, MAX_SIZE = 0.04, 0.25
TRAINING_FAMILIES = tuple(f for f in FAMILIES if f not in HOLDOUT_FAMILIES)
# Seeds: training models draw from [0, 1e6), holdout models from [1e6, 2e6).
HOLDOUT_SEED_OFFSET = 1_000_000


@dataclass(frozen=True)
class ProceduralSpec:
    family: str
    seed: int

    @property
    def name(self) -> str:
        return f"proc_{self.family}_{self.seed}"


def make_procedural(family: str, seed: int) -> trimesh.Trimesh:
    """One watertight shape of ``family`` from ``seed``, on its footprint."""
    if family not in FAMILIES:
        raise KeyError(f"unknown procedural family {family!r} (known: {', '.join(FAMILIES)})")
    rng = np.random.default_rng([seed, list(FAMILIES).index(family)])
    mesh = FAMILIES[family](rng)
    mesh.merge_vertices()
    largest = float(mesh.extents.max())
    if not MIN_SIZE <= largest <= MAX_SIZE:  # a rare draw (a random union, say) off the hand's range
        mesh.apply_scale(np.clip(largest, MIN_SIZE, MAX_SIZE) / largest)
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        raise RuntimeError(f"procedural {family} seed {seed} is not watertight")
    # Lie the shape flat with a random heading: the camera sees every side.
    mesh.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi), [0, 0, 1]))
    return centre_on_footprint(mesh)


def parse_procedural_name(name: str) -> ProceduralSpec:
    if not name.startswith("proc_"):
        raise KeyError(f"{name!r} is not a procedural object name (proc_<family>_<seed>)")
    family, _, seed = name[len("proc_"):].rpartition("_")
    return ProceduralSpec(family, int(seed))
