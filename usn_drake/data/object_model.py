"""Turns a watertight mesh into a Drake-loadable object model, cached on disk.

Drake renders .obj files with normals and treats any mesh used for contact as
its convex hull, so a non-convex object is given a convex decomposition (CoACD)
whose pieces carry compliant hydroelastic properties: fingers then touch the
object's real shape, and the squeezed object does not creep out of the hand.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh

from usn_drake.fileio import cache_root

CACHE_VERSION = 2  # 2: convex pieces simplified to max_hull_vertices


# Pa, an effective contact stiffness (not Young's modulus). YCB objects are cans, bottles and
# boxes, nearly rigid like the planner's shapes. At 5e5 Pa Drake's fingers sank on after touching, most where a link touched near its joint:
# planner and Drake closed angles 4.2 deg apart (median, `bench fidelity --object-motion still`,
# 100 poses); 0.95 deg at 5e6, 0.7 deg at 2e7. Trials (48 at yaw 0): sn 11 of 21 held at both 5e5
# and 5e6; the oracle's fingertip grasps on the apple and the cups slip at 5e6 (12 -> 9 of 20) and
# more at 2e7 (7). The trials' simulation runs 1.7-1.8x faster at 5e6 than at 5e5.
OBJECT_HYDROELASTIC_MODULUS = 5.0e6
OBJECT_MODULUS_RANGE = (1.0e4, 1.0e10)   # Pa: what scenarios and `bench fidelity` accept


@dataclass(frozen=True)
class ObjectModelOptions:
    mass: float | None = None          # kg; None: from density and volume
    density: float = 500.0             # kg/m^3, used when mass is None
    friction: float = 1.0              # the paper's GraspIt value (rubber on wood/plastic)
    hydroelastic_modulus: float = OBJECT_HYDROELASTIC_MODULUS
    max_convex_pieces: int = 16
    decomposition_threshold: float = 0.08  # CoACD concavity threshold
    # Vertices kept per convex piece. Every hull face the hand touches becomes a contact
    # polygon that SAP solves for: CoACD's ~1,000-vertex hulls made a grasp step cost
    # ~8 ms; 64 vertices keep the pieces within a few mm of the mesh.
    max_hull_vertices: int = 64


@dataclass(frozen=True)
class ObjectModel:
    name: str
    sdf_path: Path
    visual_path: Path
    collision_paths: tuple[Path, ...]
    mass: float
    bounds: np.ndarray  # 2x3, object frame


def _key(name: str, mesh: trimesh.Trimesh, settings: dict) -> str:
    h = hashlib.sha1()
    h.update(f"{CACHE_VERSION}|{name}|{json.dumps(settings, sort_keys=True)}".encode())
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()[:16]


def _decomposition_settings(options: ObjectModelOptions) -> dict:
    """The options the convex pieces depend on: mass, friction and stiffness do not, so changing
    those reuses the (slow) decomposition."""
    return {"max_convex_pieces": options.max_convex_pieces, "decomposition_threshold": options.decomposition_threshold,
            "max_hull_vertices": options.max_hull_vertices}


def cached_convex_pieces(name: str, mesh: trimesh.Trimesh, options: ObjectModelOptions) -> list[trimesh.Trimesh]:
    """``convex_pieces``, computed once per mesh and decomposition settings and kept on disk."""
    folder = cache_root() / "objects" / "pieces" / f"{name}-{_key(name, mesh, _decomposition_settings(options))}"
    if (folder / "count.json").exists():
        count = json.loads((folder / "count.json").read_text())["pieces"]
        return [trimesh.load_mesh(folder / f"piece_{i}.obj", force="mesh") for i in range(count)]
    print(f"usn-drake: convex decomposition of {name} (once; cached in {folder.parent})", file=sys.stderr, flush=True)
    pieces = convex_pieces(mesh, options)

    def fill(tmp: Path) -> None:
        for i, piece in enumerate(pieces):
            piece.export(tmp / f"piece_{i}.obj")
        (tmp / "count.json").write_text(json.dumps({"pieces": len(pieces)}))

    _publish_folder(folder, fill, "count.json")
    return pieces


def convex_pieces(mesh: trimesh.Trimesh, options: ObjectModelOptions) -> list[trimesh.Trimesh]:
    """CoACD convex decomposition; a convex mesh is returned as its own hull."""
    hull = mesh.convex_hull
    if mesh.is_watertight and mesh.volume > 0.97 * hull.volume:
        return [simplify_hull(hull, options.max_hull_vertices)]
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        threshold=options.decomposition_threshold,
        max_convex_hull=options.max_convex_pieces,
        preprocess_resolution=30,
        resolution=1000,
        mcts_iterations=60,
        mcts_max_depth=2,
        seed=0,
    )
    return [simplify_hull(trimesh.Trimesh(v, f).convex_hull, options.max_hull_vertices) for v, f in parts]


def simplify_hull(hull: trimesh.Trimesh, max_vertices: int, tolerance: float = 5e-4) -> trimesh.Trimesh:
    """The hull of at most ``max_vertices`` of its vertices, grown greedily as quickhull does:
    start from the six axis extremes and keep adding the vertex farthest outside, until none
    is more than ``tolerance`` outside or the budget is spent. The piece only shrinks, and
    by as little as the budget allows."""
    from scipy.spatial import ConvexHull

    v = np.asarray(hull.vertices, float)
    if len(v) <= max_vertices:
        return hull
    chosen = sorted({int(i) for axis in range(3) for i in (np.argmin(v[:, axis]), np.argmax(v[:, axis]))})
    while len(chosen) < max_vertices:
        try:
            planes = ConvexHull(v[chosen]).equations
        except Exception:  # degenerate start (flat): add the point farthest from the centroid
            chosen.append(int(np.argmax(np.linalg.norm(v - v[chosen].mean(0), axis=1))))
            continue
        outside = (v @ planes[:, :3].T + planes[:, 3]).max(axis=1)
        worst = int(np.argmax(outside))
        if outside[worst] <= tolerance:
            break
        chosen.append(worst)
    return trimesh.convex.convex_hull(v[chosen])


def _inertia_xml(mesh: trimesh.Trimesh, mass: float) -> str:
    scaled = mesh.copy()
    scaled.density = mass / mesh.volume
    com = scaled.center_mass
    I = scaled.moment_inertia  # about the centre of mass, object axes
    return (f"<inertial><pose>{com[0]:.6g} {com[1]:.6g} {com[2]:.6g} 0 0 0</pose><mass>{mass:.6g}</mass>"
            f"<inertia><ixx>{I[0, 0]:.6g}</ixx><ixy>{I[0, 1]:.6g}</ixy><ixz>{I[0, 2]:.6g}</ixz>"
            f"<iyy>{I[1, 1]:.6g}</iyy><iyz>{I[1, 2]:.6g}</iyz><izz>{I[2, 2]:.6g}</izz></inertia></inertial>")


def _sdf(name: str, mesh: trimesh.Trimesh, mass: float, n_pieces: int, options: ObjectModelOptions) -> str:
    collisions = "".join(
        f'<collision name="collision_{i}"><geometry><mesh><uri>collision_{i}.obj</uri></mesh></geometry>'
        f"<drake:proximity_properties><drake:compliant_hydroelastic/>"
        f"<drake:hydroelastic_modulus>{options.hydroelastic_modulus:.6g}</drake:hydroelastic_modulus>"
        f"<drake:hunt_crossley_dissipation>3.0</drake:hunt_crossley_dissipation>"
        f"<drake:mu_dynamic>{options.friction}</drake:mu_dynamic><drake:mu_static>{options.friction}</drake:mu_static>"
        f"</drake:proximity_properties></collision>"
        for i in range(n_pieces)
    )
    return (
        '<?xml version="1.0"?>\n<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n'
        f'<model name="{name}"><link name="object">{_inertia_xml(mesh, mass)}'
        f'<visual name="visual"><geometry><mesh><uri>visual.obj</uri></mesh></geometry>'
        f"<material><diffuse>0.85 0.65 0.15 1</diffuse></material></visual>"
        f"{collisions}</link></model>\n</sdf>\n"
    )


def build_object_model(name: str, mesh: trimesh.Trimesh,
                       options: ObjectModelOptions = ObjectModelOptions()) -> ObjectModel:
    """Write (or reuse from the cache) ``object.sdf`` with its visual and collision meshes."""
    if not mesh.is_watertight or mesh.volume <= 0:
        raise ValueError(f"object {name!r}: mesh is not watertight with positive volume; clean it first")
    folder = cache_root() / "objects" / f"{name}-{_key(name, mesh, asdict(options))}"
    meta_path = folder / "meta.json"
    if not meta_path.exists():
        print(f"usn-drake: writing the object model of {name} (cached in {folder.parent})", file=sys.stderr, flush=True)
        _write_model_folder(folder, name, mesh, options)
    meta = json.loads(meta_path.read_text())
    return ObjectModel(
        name=name,
        sdf_path=folder / "object.sdf",
        visual_path=folder / "visual.obj",
        collision_paths=tuple(folder / f"collision_{i}.obj" for i in range(meta["pieces"])),
        mass=meta["mass"],
        bounds=np.array(meta["bounds"]),
    )


def write_pieces_model(folder: Path, name: str, pieces: list[trimesh.Trimesh], mass: float,
                       options: ObjectModelOptions = ObjectModelOptions()) -> Path:
    """``object.sdf`` for a shape already given as convex pieces (world or any frame), in
    ``folder`` (made if missing): an estimated shape's model, for one grasp ranking, not cached.
    Its inertia is that of the pieces at uniform density; returns the SDF's path."""
    if not pieces or mass <= 0:
        raise ValueError(f"object {name!r}: needs at least one convex piece and a positive mass")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    union = trimesh.util.concatenate(pieces)
    union.export(folder / "visual.obj", include_normals=True)
    for i, piece in enumerate(pieces):
        piece.export(folder / f"collision_{i}.obj", include_normals=True)
    path = folder / "object.sdf"
    path.write_text(_sdf(name, union, mass, len(pieces), options))
    return path


def _write_model_folder(folder: Path, name: str, mesh: trimesh.Trimesh, options: ObjectModelOptions) -> None:
    """Build in a temporary folder and rename it into place: never half a model."""
    mass = options.mass if options.mass is not None else options.density * mesh.volume
    pieces = cached_convex_pieces(name, mesh, options)

    def fill(tmp: Path) -> None:
        mesh.export(tmp / "visual.obj", include_normals=True)
        for i, piece in enumerate(pieces):
            piece.export(tmp / f"collision_{i}.obj", include_normals=True)
        (tmp / "object.sdf").write_text(_sdf(name, mesh, mass, len(pieces), options))
        meta = {"name": name, "mass": mass, "pieces": len(pieces), "bounds": mesh.bounds.tolist(),
                "volume": mesh.volume, "options": asdict(options)}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2))

    _publish_folder(folder, fill, "meta.json")


def _publish_folder(folder: Path, fill, marker: str) -> None:
    """``fill`` a temporary sibling folder, then rename it to ``folder``: readers never see half of
    it. If another process got there first, its folder (complete once ``marker`` exists) stays."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
    try:
        fill(tmp)
        try:
            os.rename(tmp, folder)
        except OSError:
            if not (folder / marker).exists():  # lost a race with nothing usable: retry once
                shutil.rmtree(folder, ignore_errors=True)
                os.rename(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
