"""Procedural household-like objects: 13 parametric families of watertight meshes.

Every shape is drawn from a seed, sized 4-25 cm in its largest dimension and no
wider than about 12 cm across its narrowest horizontal span, so that an open
Barrett hand (about 30 cm span) can close on it. Composites are joined with a
real boolean union (manifold3d), so they stay watertight. Each mesh is
re-centred on its footprint (x-y centre at the origin, bottom at z = 0).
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
    return trimesh.creation.box(extents=[rng.uniform(0.04, 0.11), rng.uniform(0.04, 0.11), rng.uniform(0.04, 0.22)])


def can(rng):
    return trimesh.creation.cylinder(radius=rng.uniform(0.025, 0.055), height=rng.uniform(0.05, 0.2),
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
    mesh.apply_scale([rng.uniform(0.025, 0.055), rng.uniform(0.025, 0.055), rng.uniform(0.03, 0.09)])
    return mesh


def torus(rng):
    major = rng.uniform(0.035, 0.06)
    return trimesh.creation.torus(major_radius=major, minor_radius=rng.uniform(0.012, 0.45 * major),
                                  major_sections=SECTIONS, minor_sections=16)


def capsule(rng):
    mesh = trimesh.creation.capsule(height=rng.uniform(0.04, 0.16), radius=rng.uniform(0.02, 0.045),
                                    count=[SECTIONS, SECTIONS // 2])
    if rng.random() < 0.5:  # lying on its side
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return mesh


def superquadric(rng):
    """Marching cubes of |x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) <= 1."""
    from skimage import measure

    a, b, c = rng.uniform(0.025, 0.06), rng.uniform(0.025, 0.06), rng.uniform(0.03, 0.1)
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


FAMILIES: dict[str, Callable[[np.random.Generator], trimesh.Trimesh]] = {
    "box": box, "can": can, "bottle": bottle, "mug": mug, "bowl": bowl, "cone": cone,
    "ellipsoid": ellipsoid, "torus": torus, "capsule": capsule, "superquadric": superquadric,
    "hammer": hammer, "spray_bottle": spray_bottle, "bracket": bracket,
}
# Families the network never sees in training: the holdout-model split tests
# generalisation to new kinds of shapes, not just new sizes.
HOLDOUT_FAMILIES = ("spray_bottle", "bracket")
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
