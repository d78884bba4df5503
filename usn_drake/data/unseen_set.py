"""The shipped unseen objects, ``models/objects/unseen/``: six household-like shapes the shipped
networks never trained on, for ``experiment trials --meshes``.

Each is a procedural shape of a holdout-only family (``procedural.HOLDOUT_FAMILIES``) at a
holdout seed (>= ``procedural.HOLDOUT_SEED_OFFSET``), so the split rule
(``catalog.is_holdout``) keeps it out of every training set on two counts. The seeds start at
1,000,100, past the 1,000,000-1,000,003 that the shipped networks' holdout-model evaluation used,
so these shapes are new to that evaluation too. Each mesh is written as a plain OBJ (micrometre
vertices, no header), with its mass sidecar and the folder's model card, so that

    .venv/bin/python -m usn_drake.data.unseen_set --out models/objects/unseen

rewrites the folder bit for bit (with the pinned trimesh and manifold3d that make the shapes).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from usn_drake.data import procedural

FOLDER = Path(__file__).resolve().parents[2] / "models" / "objects" / "unseen"
MAX_FILE_BYTES = 300_000


@dataclass(frozen=True)
class UnseenObject:
    family: str
    seed: int
    density: float      # kg/m^3 of the whole closed solid: the object's mass over its outer volume
    what: str           # the household object it stands for, and why that density

    @property
    def name(self) -> str:
        return f"{self.family}_{self.seed}"


UNSEEN = (
    UnseenObject("spray_bottle", 1_000_100, 650.0,
                 "a trigger spray bottle of cleaner, partly full: water-like liquid (1,000 kg/m^3) in about 60 % "
                 "of the solid (the trigger head and the air above the liquid are empty), plus its plastic"),
    UnseenObject("spray_bottle", 1_000_105, 650.0, "a larger spray bottle, filled as the other"),
    UnseenObject("shampoo", 1_000_102, 850.0,
                 "a standing shampoo bottle, mostly full: shampoo (about 1,020 kg/m^3) in about 80 % of the "
                 "solid, the rest the neck and the air under the cap"),
    UnseenObject("shampoo", 1_000_103, 850.0, "a flat shampoo bottle lying on its broad side, filled as the other"),
    UnseenObject("bracket", 1_000_100, 550.0, "a softwood (pine, 450-600 kg/m^3) shelf or corner bracket"),
    UnseenObject("t_profile", 1_000_101, 700.0, "a hardwood (oak, 650-750 kg/m^3) T moulding lying on its side"),
)


def unseen_mesh(obj: UnseenObject) -> trimesh.Trimesh:
    """The object's watertight shape on its footprint, as the generator makes it."""
    return procedural.make_procedural(obj.family, obj.seed)


def obj_text(mesh: trimesh.Trimesh) -> str:
    """A plain OBJ: vertices to the micrometre, 1-based triangles; the same text for the same mesh."""
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in np.asarray(mesh.vertices, float)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(mesh.faces, int)]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Written:
    """What the model card says of one object."""

    obj: UnseenObject
    footprint_cm: tuple[float, float]   # the smallest rectangle around it on the table, long side first
    height_cm: float
    volume_cm3: float
    mass_kg: float
    file_bytes: int


def write_unseen_set(out: Path = FOLDER) -> list[Written]:
    """Write every object's OBJ and sidecar and the README into ``out``; each file is checked to be
    a closed mesh the trials accept, 4-25 cm, and under ``MAX_FILE_BYTES``."""
    from usn_drake.data.user_meshes import mesh_file_problem

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for obj in UNSEEN:
        if obj.family not in procedural.HOLDOUT_FAMILIES or obj.seed < procedural.HOLDOUT_SEED_OFFSET:
            raise ValueError(f"{obj.name}: not a holdout-only family at a holdout seed")
        mesh = unseen_mesh(obj)
        text = obj_text(mesh)
        path = out / f"{obj.name}.obj"
        path.write_text(text)
        problem = mesh_file_problem(path)
        if problem or len(text) > MAX_FILE_BYTES:
            raise RuntimeError(f"{path}: {problem or f'{len(text)} bytes, over {MAX_FILE_BYTES}'}")
        largest = float(mesh.extents.max())
        if not procedural.MIN_SIZE <= largest <= procedural.MAX_SIZE:
            raise RuntimeError(f"{path}: {largest * 100:.1f} cm across, outside 4-25 cm")
        mass = round(obj.density * float(mesh.volume), 3)
        (out / f"{obj.name}.json").write_text(json.dumps({"mass": mass}) + "\n")
        _, rect = trimesh.bounds.oriented_bounds_2D(np.asarray(mesh.vertices)[:, :2])
        footprint = tuple(sorted((round(float(e) * 100, 1) for e in rect), reverse=True))
        written.append(Written(obj, footprint, round(float(mesh.extents[2]) * 100, 1),
                               round(float(mesh.volume) * 1e6, 1), mass, len(text)))
    (out / "README.md").write_text(model_card(written))
    return written


def model_card(written: list[Written]) -> str:
    rows = [f"| `{w.obj.name}.obj` | {w.obj.family} | {w.obj.seed:,} | {w.footprint_cm[0]} × {w.footprint_cm[1]} "
            f"× {w.height_cm} | {w.volume_cm3:,} | {w.obj.density:g} | {w.mass_kg} | {w.file_bytes / 1024:.0f} KB |"
            for w in written]
    kinds = [f"- `{w.obj.name}`: {w.obj.what}." for w in written]
    families = ", ".join(f"`{f}`" for f in procedural.HOLDOUT_FAMILIES)
    return "\n".join([
        "# Model card: the shipped unseen objects",
        "",
        "Six household-like objects for `usn-drake experiment trials --meshes models/objects/unseen`: E3's",
        "protocol (viewpoints, yaws, methods, seeds) on shapes the shipped networks never trained on.",
        "Written by `usn_drake/data/unseen_set.py` (`.venv/bin/python -m usn_drake.data.unseen_set`), which",
        "rewrites this folder bit for bit; do not edit the files by hand.",
        "",
        "| file | family | seed | footprint × height (cm) | volume (cm³) | density (kg/m³) | mass (kg) | file |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "What each stands for, and why its density (the mass over the closed solid's volume; the",
        "mass is in the `<stem>.json` beside each mesh, which the trials use):",
        "",
        *kinds,
        "",
        "**Why unseen.** Every shape comes from the procedural generator (`usn_drake/data/procedural.py`),",
        f"of a holdout-only family ({families}: never in any training split) at a seed from 1,000,000 up",
        "(holdout models only). The split rule is `catalog.is_holdout`: a procedural object is a holdout",
        "model if its seed is >= 1,000,000 or its family is holdout-only, and holdout models are never",
        "trained on, in any view. These meet both conditions. Their seeds start at 1,000,100, past the",
        "1,000,000-1,000,003 of the shipped networks' holdout-model evaluation (`models/completion/README.md`),",
        "so they are new to it too. They are relatives of training families (bottles, flat boxes,",
        "L profiles, plates) but shapes of their own kinds.",
        "",
        "**Files.** Plain OBJ in metres, vertices to the micrometre, closed (watertight) and one body, the",
        "frame at the centre of the footprint with z = 0 on the table; each passes the checks of",
        "`data make --meshes` (`usn_drake/data/user_meshes.py`). The heading they were generated at is",
        "random; the trials turn each object to the protocol's yaws from there.",
        "",
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write the shipped unseen objects (OBJ, mass sidecars, README)")
    parser.add_argument("--out", default=str(FOLDER), help=f"folder (default: {FOLDER})")
    args = parser.parse_args(argv)
    for w in write_unseen_set(Path(args.out)):
        print(f"{w.obj.name}: {w.footprint_cm[0]} x {w.footprint_cm[1]} x {w.height_cm} cm, {w.mass_kg} kg, "
              f"{w.file_bytes} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
