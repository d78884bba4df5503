"""The user's own object meshes as named objects: for datasets, evaluation and the station.

A mesh file becomes the object ``mesh:<absolute path>``. It is cleaned and
re-centred on its footprint as the YCB meshes are (``ycb.clean_mesh``,
``ycb.centre_on_footprint``), and must then be a closed mesh in metres of a
size the hand can hold (``cloud_io.mesh_problem``). Datasets record each
file's digest, so a file edited between two runs of the same build is caught
instead of mixing two shapes under one name.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import trimesh

from usn_drake.errors import DatasetError

MESH_PREFIX = "mesh:"
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")   # single-file formats: the digest covers the shape


def is_mesh_object(name: str) -> bool:
    return name.startswith(MESH_PREFIX)


def absolute_path(path: str | Path) -> str:
    """Absolute, without following symbolic links (a link's name keeps the file's type, which
    stores that keep files under hash names do not)."""
    return os.path.abspath(os.path.expanduser(str(path)))


def mesh_object_name(path: str | Path) -> str:
    """The object name of a mesh file (its absolute path, so workers and later runs find it)."""
    return MESH_PREFIX + absolute_path(path)


def mesh_object_path(name: str) -> Path:
    if not is_mesh_object(name):
        raise ValueError(f"{name!r} is not a mesh object name (it starts with {MESH_PREFIX!r})")
    return Path(name[len(MESH_PREFIX):])


def _cleaned(path: str | Path) -> tuple[trimesh.Trimesh | None, str | None]:
    """(the cleaned mesh, None), or (None, why the file cannot be an object): found, readable,
    triangles, in metres, watertight once cleaned."""
    from usn_drake.data.ycb import clean_mesh
    from usn_drake.geometry.cloud_io import mesh_problem

    if not Path(path).is_file():
        return None, "not found"
    try:
        mesh = trimesh.load_mesh(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        return None, f"cannot read it ({type(exc).__name__}: {exc})"
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        return None, "holds no triangles"
    too_big = mesh_problem(mesh)
    if too_big and "spans" in too_big:       # units first: cleaning a millimetre mesh is no help
        return None, f"the mesh {too_big}"
    try:
        cleaned = clean_mesh(mesh)
    except Exception as exc:
        return None, f"cannot be cleaned into a closed mesh ({type(exc).__name__}: {exc})"
    problem = mesh_problem(cleaned)
    return (None, f"the mesh {problem}") if problem else (cleaned, None)


def mesh_file_problem(path: str | Path) -> str | None:
    """Why the mesh file cannot be an object (None: it can)."""
    return _cleaned(path)[1]


def load_mesh_object(path: str | Path) -> trimesh.Trimesh:
    """The cleaned mesh of a file, its frame at the centre of its footprint (z = 0 on the table).
    DatasetError names the file when it cannot be an object."""
    from usn_drake.data.ycb import centre_on_footprint

    mesh, problem = _cleaned(path)
    if problem:
        raise DatasetError(f"{path}: {problem}")
    return centre_on_footprint(mesh)


def find_mesh_files(paths: str, option: str) -> tuple[str, ...]:
    """Absolute paths of the mesh files named by a comma-separated list of files and folders
    (a folder: its files ending in ``MESH_SUFFIXES``, sorted, not recursive, hidden files
    skipped). A whole argument that exists is one path, commas and all. ``option`` names the
    command-line option in errors."""
    found: list[str] = []
    items = [paths] if Path(paths).expanduser().exists() else [p.strip() for p in paths.split(",")]
    for item in items:
        if not item:
            continue
        path = Path(item).expanduser()
        if path.is_dir():
            files = sorted(p for p in path.iterdir()
                           if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in MESH_SUFFIXES)
            if not files:
                raise DatasetError(f"{option} {path}: no mesh files in this folder ({', '.join(MESH_SUFFIXES)})")
        elif path.is_file():
            files = [path]
        else:
            raise DatasetError(f"{option} {path}: no such file or folder")
        found += [absolute_path(p) for p in files]
    if not found:
        raise DatasetError(f"{option}: no mesh files given")
    return tuple(dict.fromkeys(found))


def file_digest(path: str | Path) -> str:
    """The first 16 hex digits of the file's SHA-256."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]
