"""The user's own mesh files as trial objects: each checked once, named by its stem, and weighed.

The checks are those of ``data make --meshes`` (``user_meshes``: found,
readable, in metres, closed once cleaned), and every file at fault is named
before any trial runs. A mesh weighs what its sidecar ``<stem>.json`` beside it
says (``{"mass": kg}``), else the scenario's ``object.density`` times its
volume (the station's own rule for an object without a mass). The digest and
the mass go into an experiment folder's settings, so a resumed run whose files
changed is refused instead of mixing two shapes under one name.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from usn_drake.errors import DatasetError

MAX_MASS_KG = 20.0              # the scenario's range for object.mass
# A name is a row's key part and an --only KEYS entry: no separators, quotes or spaces.
NAME = re.compile(r"[\w.+-]+")


@dataclass(frozen=True)
class MeshObject:
    """One mesh file as a trial's object."""

    file: str                   # absolute path
    name: str                   # the file's stem: the object's name in rows and keys
    digest: str                 # ``user_meshes.file_digest``
    mass_kg: float | None       # from the sidecar; None: density x volume
    mass_source: str            # "sidecar" or "density"


def sidecar_path(mesh_file: str | Path) -> Path:
    return Path(mesh_file).with_suffix(".json")


def sidecar_mass(mesh_file: str | Path) -> float | None:
    """The mass (kg) in the mesh's sidecar, None when it has none; DatasetError names a sidecar
    that is not ``{"mass": kg}`` with 0 < kg <= 20."""
    path = sidecar_path(mesh_file)
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot read it as JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(doc, dict) or set(doc) != {"mass"}:
        raise DatasetError(f'{path}: a mesh\'s sidecar must be {{"mass": kg}} and nothing else, got {doc!r}')
    mass = doc["mass"]
    if isinstance(mass, bool) or not isinstance(mass, (int, float)) or not (math.isfinite(mass)
                                                                           and 0 < mass <= MAX_MASS_KG):
        raise DatasetError(f"{path}: mass must be a number of kg in (0, {MAX_MASS_KG:g}], got {mass!r}")
    return float(mass)


def mesh_objects(files: Sequence[str]) -> tuple[MeshObject, ...]:
    """The files (absolute paths, as ``user_meshes.find_mesh_files`` gives them) as trial objects.
    DatasetError names every file at fault: a bad mesh or sidecar, a stem that cannot be a
    name, two files of the same stem."""
    from usn_drake.data.user_meshes import file_digest, mesh_file_problem

    problems, found, by_name = [], [], {}
    for file in files:
        name = Path(file).stem
        problem = mesh_file_problem(file)
        if problem:
            problems.append(f"{file}: {problem}")
            continue
        if not NAME.fullmatch(name):
            problems.append(f"{file}: its stem {name!r} names the object in every row and key; rename the file "
                            "to letters, digits and . _ + - only")
            continue
        if name in by_name:
            problems.append(f"{by_name[name]} and {file}: both would be the object {name!r}; rename one")
            continue
        try:
            mass = sidecar_mass(file)
        except DatasetError as exc:
            problems.append(str(exc))
            continue
        by_name[name] = file
        found.append(MeshObject(file, name, file_digest(file), mass, "density" if mass is None else "sidecar"))
    if problems:
        raise DatasetError("; ".join(problems))
    return tuple(found)
