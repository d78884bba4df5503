"""Shape-completion datasets: partial-view grids and ground-truth grids, in shards.

Three splits, as in the paper: ``train`` (training models, training views),
``holdout_view`` (training models seen from new viewpoints) and
``holdout_model`` (objects never trained on). Each example is one object seen
by one camera; the input is the partial cloud's occupancy in the Varley-fit
grid and the target the full mesh's solid voxelization in the same frame.

Shards are compressed .npz files written atomically, so an interrupted build
resumes by skipping the shards already on disk. The job list is a pure
function of the spec, so a resumed build makes exactly the same dataset.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import trimesh

from usn_drake.data import catalog
from usn_drake.data.user_meshes import absolute_path, file_digest, is_mesh_object, mesh_file_problem, mesh_object_name
from usn_drake.data.views import CameraIntrinsics, DepthNoise, ViewAugmentation, render_partial_view, sample_viewpoint
from usn_drake.errors import DatasetError  # noqa: F401 (re-exported)
from usn_drake.fileio import write_json, write_with
from usn_drake.geometry.grids import GRID_SIZE, GridFrame, occupancy_from_points, solid_voxelize, varley_fit

SPLITS = ("train", "holdout_view", "holdout_model")
FORMAT_VERSION = 1
MIN_VIEW_POINTS = 40


@dataclass(frozen=True)
class DatasetSpec:
    procedural_per_family: int = 40        # training models per training family
    procedural_holdout_per_family: int = 4  # holdout models per family (all families)
    use_ycb: bool = True
    views_train: int = 16                  # per training model
    views_holdout_view: int = 2            # per training model, new viewpoints
    views_holdout_model: int = 8           # per holdout model
    noise: bool = True
    seed: int = 0
    shard_size: int = 256
    grid_size: int = GRID_SIZE
    augment: bool = False                  # randomised training views (ViewAugmentation); train split only
    augment_fraction: float = 1.0          # ... this share of them (the rest rendered as the station sees)
    meshes_train: tuple[str, ...] = ()     # the user's own mesh files (absolute paths) trained on
    meshes_holdout: tuple[str, ...] = ()   # ... and kept for the holdout_model split
    views_meshes: int = 0                  # training views per own mesh (0: views_train), to weigh them up
    views_ycb: int = 0                     # training views per YCB training object (0: views_train)

    def __post_init__(self):
        if not 0.0 <= self.augment_fraction <= 1.0:
            raise DatasetError(f"spec.augment_fraction: must be in [0, 1], got {self.augment_fraction}")
        # From a dataset.json the lists come back as lists: the spec stays hashable and comparable.
        for name in ("meshes_train", "meshes_holdout"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not all(isinstance(p, (str, os.PathLike)) for p in value):
                raise DatasetError(f"spec.{name}: expected a list of mesh file paths, got {value!r}")
            object.__setattr__(self, name, tuple(absolute_path(p) for p in value))
        both = sorted(set(self.meshes_train) & set(self.meshes_holdout))
        if both:
            raise DatasetError(f"{both[0]}: both a training mesh and a holdout mesh (the split is by object)")

    def models(self, split: str) -> tuple[str, ...]:
        ycb_train = catalog.ycb_training() if self.use_ycb else ()
        ycb_hold = catalog.YCB_HOLDOUT if self.use_ycb else ()
        if split in ("train", "holdout_view"):
            return (catalog.procedural_training(self.procedural_per_family) + ycb_train
                    + tuple(mesh_object_name(p) for p in self.meshes_train))
        if split == "holdout_model":
            return (catalog.procedural_holdout(self.procedural_holdout_per_family) + ycb_hold
                    + tuple(mesh_object_name(p) for p in self.meshes_holdout))
        raise DatasetError(f"unknown split {split!r} (splits: {', '.join(SPLITS)})")

    def views(self, split: str, name: str | None = None) -> int:
        """Views per model of a split (of the model ``name``: own meshes may have their own count)."""
        if split == "train" and self.views_meshes and name is not None and is_mesh_object(name):
            return self.views_meshes
        if split == "train" and self.views_ycb and self.use_ycb and name in catalog.ycb_training():
            return self.views_ycb
        return {"train": self.views_train, "holdout_view": self.views_holdout_view,
                "holdout_model": self.views_holdout_model}[split]


@dataclass(frozen=True)
class Job:
    split: str
    object_name: str
    object_index: int
    view: int
    seed: tuple[int, ...]


def jobs_for(spec: DatasetSpec, split: str) -> list[Job]:
    """All examples of a split, object-major (a shard touches few objects)."""
    split_id = SPLITS.index(split)
    names = spec.models(split)
    return [Job(split, name, i, v, (spec.seed, split_id, i, v))
            for i, name in enumerate(names) for v in range(spec.views(split, name))]


@dataclass
class Example:
    inputs: np.ndarray      # bool n^3: voxels holding observed points
    targets: np.ndarray     # bool n^3: voxel centres inside the full mesh
    frame: GridFrame
    X_WC: np.ndarray
    points_W: np.ndarray = field(repr=False)
    mesh: trimesh.Trimesh | None = field(default=None, repr=False)   # the mesh rendered (rescaled when augmented)


def augmentation_for(spec: DatasetSpec, split: str) -> ViewAugmentation | None:
    """Only training views are randomised: the holdout splits keep the station's camera model."""
    return ViewAugmentation() if spec.augment and split == "train" else None


def is_augmented(spec: DatasetSpec, job: Job) -> bool:
    """Whether this view is randomised: all of them at ``augment_fraction`` 1 (as before); else a
    coin of the view's own, drawn apart from its rendering stream so that stream is unchanged."""
    if not spec.augment or job.split != "train":
        return False
    if spec.augment_fraction >= 1.0:
        return True
    return bool(np.random.default_rng((*job.seed, 0xA5)).random() < spec.augment_fraction)


def make_example(mesh, rng: np.random.Generator, spec: DatasetSpec,
                 intrinsics: CameraIntrinsics = CameraIntrinsics(),
                 augmentation: ViewAugmentation | None = None) -> Example:
    """One random view of ``mesh`` (object frame = world) and its two grids.

    With ``augmentation`` the object is rescaled and the camera, sensor noise
    and occlusion are drawn from its ranges (the target is the rescaled mesh)."""
    if augmentation is not None:
        mesh = mesh.copy()
        mesh.apply_scale(augmentation.object_scale(rng))
    lo, hi = mesh.bounds
    target = (lo + hi) / 2
    noise = DepthNoise() if spec.noise else None
    for _ in range(8):
        if augmentation is None:
            X_WC = sample_viewpoint(rng, target)
            view = render_partial_view(mesh, X_WC, intrinsics, noise=noise, rng=rng)
        else:
            X_WC = augmentation.viewpoint(rng, target)
            noise_here = augmentation.noise(rng, noise) if noise is not None else None
            view = augmentation.occlude(render_partial_view(mesh, X_WC, intrinsics, noise=noise_here, rng=rng), rng)
        if len(view.points_W) >= MIN_VIEW_POINTS:
            break
    else:
        raise DatasetError(f"no view of the object with {MIN_VIEW_POINTS}+ points after 8 tries")
    frame = varley_fit(view.points_W, X_WC[:3, :3], size=spec.grid_size)
    inputs, _ = occupancy_from_points(view.points_W, frame)
    targets = solid_voxelize(mesh, frame)
    return Example(inputs, targets, frame, X_WC, view.points_W, mesh)


def shard_path(out: Path, split: str, index: int) -> Path:
    return out / split / f"shard-{index:05d}.npz"


def _build_shard(args: tuple[DatasetSpec, str, int, list[Job], str]) -> tuple[str, int, int]:
    spec, split, index, jobs, out = args
    inputs, targets, frames, poses, object_ids = [], [], [], [], []
    augmentation = augmentation_for(spec, split)
    for job in jobs:
        mesh = catalog.load_object(job.object_name)
        ex = make_example(mesh, np.random.default_rng(job.seed), spec,
                          augmentation=augmentation if is_augmented(spec, job) else None)
        inputs.append(np.packbits(ex.inputs.ravel()))
        targets.append(np.packbits(ex.targets.ravel()))
        frames.append(ex.frame.as_array())
        poses.append(ex.X_WC)
        object_ids.append(job.object_index)
    path = shard_path(Path(out), split, index)
    arrays = dict(inputs=np.stack(inputs), targets=np.stack(targets), frames=np.stack(frames),
                  X_WC=np.stack(poses), object_index=np.array(object_ids, dtype=np.int32),
                  view=np.array([j.view for j in jobs], dtype=np.int32),
                  grid_size=np.array(spec.grid_size), version=np.array(FORMAT_VERSION))
    write_with(path, lambda f: np.savez_compressed(f, **arrays))
    return split, index, len(jobs)


def _shard_is_complete(path: Path, expected: int) -> bool:
    try:
        with np.load(path) as z:
            return int(z["inputs"].shape[0]) == expected
    except Exception:  # a truncated or foreign file: rebuild it
        return False


def build_dataset(out: Path, spec: DatasetSpec, splits=SPLITS, workers: int | None = None,
                  progress: bool = True) -> dict:
    """Write (or finish writing) the dataset in ``out``; returns the manifest."""
    from tqdm import tqdm

    out = Path(out)
    manifest_path = out / "dataset.json"
    digests = _check_mesh_files(spec)
    old = None
    if manifest_path.exists():
        old = read_manifest(out)
        was, now = {**_spec_json(DatasetSpec()), **old.get("spec", {})}, _spec_json(spec)
        if was != now:
            differ = ", ".join(sorted(k for k in set(was) | set(now) if was.get(k) != now.get(k)))
            raise DatasetError(f"{out} holds a dataset made with other settings ({manifest_path}: {differ} "
                               "differ); use another --out or the same options")
        changed = [p for p, d in old.get("mesh_files", {}).items() if digests.get(p) != d]
        if changed:
            raise DatasetError(f"{changed[0]}: changed since {out} was started (its digest in {manifest_path} "
                               "differs); use another --out, or put the file back")
    # Every split this run builds is listed before the first shard, and the splits an earlier run
    # built (or started: a missing shard is named when loaded) with other --splits stay listed.
    jobs = {split: jobs_for(spec, split) for split in splits}
    listed = {split: {"examples": len(j), "shards": (len(j) + spec.shard_size - 1) // spec.shard_size}
              for split, j in jobs.items()}
    kept = [s for s in SPLITS if s not in splits and old is not None and s in old["splits"]]
    manifest = {"version": FORMAT_VERSION, "spec": _spec_json(spec), "complete": False,
                "objects": {s: old["objects"][s] if s in kept else list(spec.models(s)) for s in SPLITS
                            if s in kept or s in splits},
                "splits": {s: old["splits"][s] if s in kept else listed[s] for s in SPLITS if s in kept or s in splits}}
    if digests:
        manifest["mesh_files"] = digests
    write_json(manifest_path, manifest)

    tasks, done = [], 0
    for split in splits:
        n_shards = listed[split]["shards"]
        for i in range(n_shards):
            chunk = jobs[split][i * spec.shard_size:(i + 1) * spec.shard_size]
            if _shard_is_complete(shard_path(out, split, i), len(chunk)):
                done += len(chunk)
            else:
                tasks.append((spec, split, i, chunk, str(out)))
    total = sum(listed[s]["examples"] for s in splits)
    workers = workers or min(len(os.sched_getaffinity(0)), max(1, len(tasks)))
    bar = tqdm(total=total, initial=done, unit="ex", desc="dataset", disable=not progress, smoothing=0.1)
    if workers <= 1:
        for t in tasks:
            bar.update(_build_shard(t)[2])
    else:
        with get_context("fork" if os.name == "posix" else "spawn").Pool(workers) as pool:
            for _, _, n in pool.imap_unordered(_build_shard, tasks):
                bar.update(n)
    bar.close()
    manifest["complete"] = True
    write_json(manifest_path, manifest)
    return manifest


def _spec_json(spec: DatasetSpec) -> dict:
    """The spec as dataset.json holds it (tuples as lists)."""
    return json.loads(json.dumps(asdict(spec)))


def _check_mesh_files(spec: DatasetSpec) -> dict[str, str]:
    """Every user mesh file's digest, after checking each can be an object: DatasetError names
    every file at fault, before any example is made, and a file on both sides of the split
    under two names (a copy or a link)."""
    problems, digests = [], {}
    for path in spec.meshes_train + spec.meshes_holdout:
        problem = mesh_file_problem(path)
        if problem:
            problems.append(f"{path}: {problem}")
        else:
            digests[path] = file_digest(path)
    if problems:
        raise DatasetError("; ".join(problems))
    trained = {digests[p]: p for p in spec.meshes_train}
    for path in spec.meshes_holdout:
        if digests[path] in trained:
            raise DatasetError(f"{path}: the same file as the training mesh {trained[digests[path]]} "
                               "(the split is by object)")
    return digests


def check_mesh_files_unchanged(data_dir: Path, manifest: dict) -> None:
    """DatasetError naming a user mesh file that a dataset's views were made from and that is now
    missing or different (views re-rendered from it would not be the stored ones)."""
    for path, digest in manifest.get("mesh_files", {}).items():
        if not Path(path).is_file():
            raise DatasetError(f"{path}: a mesh of {data_dir} not found (re-rendering its views needs the file "
                               "at the same path)")
        if file_digest(path) != digest:
            raise DatasetError(f"{path}: changed since {data_dir} was made (its digest in dataset.json differs)")


@dataclass
class SplitData:
    inputs: np.ndarray        # uint8, packed bits: N x ceil(n^3 / 8)
    targets: np.ndarray
    frames: np.ndarray        # N x 14 (GridFrame.as_array)
    X_WC: np.ndarray          # N x 4 x 4
    object_names: list[str]   # per example
    grid_size: int

    def __len__(self) -> int:
        return len(self.inputs)

    def unpack(self, which: str, index) -> np.ndarray:
        """Bool grids (n^3 each) of ``which`` = "inputs" | "targets" for ``index`` (int or slice/array)."""
        n = self.grid_size
        packed = getattr(self, which)[index]
        bits = np.unpackbits(np.atleast_2d(packed), axis=1, count=n ** 3).astype(bool)
        grids = bits.reshape(-1, n, n, n)
        return grids[0] if np.isscalar(index) or isinstance(index, (int, np.integer)) else grids

    def frame(self, index: int) -> GridFrame:
        return GridFrame.from_array(self.frames[index])


def read_manifest(data_dir: Path) -> dict:
    """A dataset folder's ``dataset.json``, checked: DatasetError names the file and the key at fault
    (a hand-edited or truncated manifest otherwise ends in a KeyError deep in the loader)."""
    path = Path(data_dir) / "dataset.json"
    if Path(data_dir).exists() and not Path(data_dir).is_dir():
        raise DatasetError(f"{data_dir}: is a file, not a dataset folder")
    if not path.is_file():
        raise DatasetError(f"{data_dir}: no dataset.json (make one with `usn-drake data make`)")
    try:
        manifest = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc}); rerun `usn-drake data make`") from None

    def bad(key: str, problem: str):
        raise DatasetError(f"{path}: {key}: {problem}")

    if not isinstance(manifest, dict):
        bad("(top level)", "expected an object")
    if manifest.get("version") != FORMAT_VERSION:
        bad("version", f"expected {FORMAT_VERSION}, got {manifest.get('version')!r}")
    spec = manifest.get("spec")
    if not isinstance(spec, dict):
        bad("spec", "missing or not an object")
    grid = spec.get("grid_size")
    if not isinstance(grid, int) or isinstance(grid, bool) or not 8 <= grid <= 256:
        bad("spec.grid_size", f"expected a whole number in [8, 256], got {grid!r}")
    for key in ("splits", "objects"):
        if not isinstance(manifest.get(key), dict):
            bad(key, "missing or not an object")
    for split, info in manifest["splits"].items():
        if split not in SPLITS:
            bad(f"splits.{split}", f"unknown split (splits: {', '.join(SPLITS)})")
        if not isinstance(info, dict):
            bad(f"splits.{split}", "expected an object with examples and shards")
        for key in ("examples", "shards"):
            value = info.get(key)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                bad(f"splits.{split}.{key}", f"expected a whole number >= 0, got {value!r}")
        names = manifest["objects"].get(split)
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            bad(f"objects.{split}", "expected a list of object names")
    files = manifest.get("mesh_files", {})
    if not isinstance(files, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in files.items()):
        bad("mesh_files", "expected an object of mesh file paths and their digests")
    return manifest


def load_split(data_dir: Path, split: str) -> SplitData:
    """All shards of one split (packed: 16 kB per example in memory)."""
    data_dir = Path(data_dir)
    manifest = read_manifest(data_dir)
    if split not in manifest["splits"]:
        raise DatasetError(f"{data_dir}: no split {split!r} (has {', '.join(manifest['splits'])})")
    names = manifest["objects"][split]
    parts = {k: [] for k in ("inputs", "targets", "frames", "X_WC", "object_index")}
    grid_size = manifest["spec"]["grid_size"]
    for i in range(manifest["splits"][split]["shards"]):
        path = shard_path(data_dir, split, i)
        try:
            with np.load(path) as z:
                for k in parts:
                    parts[k].append(z[k])
        except FileNotFoundError:
            raise DatasetError(f"{path}: missing shard; rerun `usn-drake data make` to finish the dataset") from None
        except Exception as exc:
            raise DatasetError(f"{path}: unreadable shard ({exc}); delete it and rerun `usn-drake data make`") from None
    if not parts["inputs"]:
        raise DatasetError(f"{data_dir}: split {split!r} is empty")
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    bad = np.flatnonzero((arrays["object_index"] < 0) | (arrays["object_index"] >= len(names)))
    if len(bad):
        raise DatasetError(f"{data_dir / 'dataset.json'}: objects.{split} lists {len(names)} objects, but the "
                           f"shards name object {int(arrays['object_index'][bad[0]])}; the manifest does not "
                           "match the shards")
    return SplitData(arrays["inputs"], arrays["targets"], arrays["frames"], arrays["X_WC"],
                     [names[i] for i in arrays["object_index"]], grid_size)
