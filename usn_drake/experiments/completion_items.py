"""Work items over a dataset's examples, shared by E1 (``jaccard``) and ``uncertainty``.

An item is one example of one split: its job (object, view, seed) comes from
the dataset's spec, and the view is re-rendered from that seed with the
dataset's code, which gives the partial cloud and the grid frame the meshes
need (the shards keep only the grids). With ``--data`` the spec is the
folder's and every re-rendered input is checked against the stored one;
without it, the spec is the shipped USN's training data (the model card's
``data make --views 24 --augment``), so ``train`` examples are the very
(augmented) views the network was trained on. The networks are loaded once per process.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

TRAINING_SPEC = {"views_train": 24, "augment": True}   # models/completion/README.md: the shipped USN's data


@dataclass(frozen=True)
class CompletionItemsConfig:
    """Args:
        data: dataset folder ("" = the shipped checkpoint's training spec, rendered on the fly).
        per_split: examples per split, evenly spaced over the split.
        samples: USN's MC-dropout samples.
        splits: which splits.
        seed: base seed of the MC-dropout draws (each example adds its index).
        usn_checkpoint, va_checkpoint: network files ("" = shipped).
    """

    data: str = ""
    per_split: int = 100
    samples: int = 10
    splits: tuple[str, ...] = ("train", "holdout_view", "holdout_model")
    seed: int = 0
    usn_checkpoint: str = ""
    va_checkpoint: str = ""

    @classmethod
    def from_args(cls, args):
        from usn_drake.experiments.checkpoint_args import checkpoint_options

        return cls(data=str(Path(args.data).resolve()) if args.data else "", per_split=args.per_split,
                   samples=args.samples, splits=tuple(args.splits), **checkpoint_options(args))

    def as_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def spec_of(config: CompletionItemsConfig):
    from usn_drake.data.dataset import DatasetSpec

    if config.data:
        from usn_drake.app.completion_eval import dataset_spec
        from usn_drake.errors import DatasetError
        from usn_drake.experiments.store import ExperimentError

        try:
            return _dataset_spec_once(config.data, dataset_spec)
        except DatasetError as exc:
            raise ExperimentError(f"--data: {exc}") from None
    return DatasetSpec(**TRAINING_SPEC)


_SPECS: dict[str, Any] = {}


def _dataset_spec_once(data: str, read) -> Any:
    """A dataset's spec, read and checked (its mesh files' digests included) once per process:
    every item asks for it, and hashing the user's meshes again per item is wasted work."""
    if data not in _SPECS:
        _SPECS[data] = read(Path(data))
    return _SPECS[data]


def items(config: CompletionItemsConfig) -> list[tuple[str, dict[str, Any]]]:
    from usn_drake.app.completion_eval import evenly_spaced
    from usn_drake.data.dataset import SPLITS, jobs_for
    from usn_drake.experiments.store import ExperimentError

    bad = [s for s in config.splits if s not in SPLITS]
    if bad:
        raise ExperimentError(f"--splits: unknown {', '.join(bad)} (splits: {', '.join(SPLITS)})")
    spec = spec_of(config)
    out = []
    for split in config.splits:
        jobs = jobs_for(spec, split)
        if not jobs:
            raise ExperimentError(f"split {split!r} of the dataset spec has no examples")
        for i in evenly_spaced(len(jobs), config.per_split):
            job = jobs[int(i)]
            out.append((f"{split}/{int(i)}", {"split": split, "index": int(i), "object": job.object_name,
                                               "view": job.view, "view_seed": list(job.seed),
                                               "dropout_seed": config.seed + int(i), "config": config.as_json()}))
    return out


_MODELS: dict[tuple, Any] = {}


def network(kind: str, checkpoint: str = ""):
    from usn_drake.completion.checkpoints import load_checkpoint
    from usn_drake.completion.sampler import DEFAULT_CHECKPOINTS

    key = (kind, checkpoint)
    if key not in _MODELS:
        _MODELS[key] = load_checkpoint(Path(checkpoint) if checkpoint else DEFAULT_CHECKPOINTS[kind],
                                       expect_kind=kind)[0]
    return _MODELS[key]


def render(params: dict[str, Any]):
    """The example's truth mesh and its re-rendered view (checked against the stored input with --data)."""
    from usn_drake.data import catalog
    from usn_drake.data.dataset import augmentation_for, make_example

    cfg = params["config"]
    spec = spec_of(CompletionItemsConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()
                                            if k in {f.name for f in fields(CompletionItemsConfig)}}))
    # As the dataset rendered it: an augmented train view rescales the object, so the truth is the
    # rescaled mesh.
    ex = make_example(catalog.load_object(params["object"]), np.random.default_rng(params["view_seed"]), spec,
                      augmentation=augmentation_for(spec, params["split"]))
    truth = ex.mesh
    if cfg["data"]:
        stored = _stored(cfg["data"], params["split"], params["index"])
        if not np.array_equal(stored[0], ex.inputs):
            raise ValueError(f"{cfg['data']}: {params['split']} example {params['index']} ({params['object']}) "
                             "does not re-render to its stored input")
        ex.targets = stored[1]
    return truth, ex


_SPLITS: dict[tuple, Any] = {}


def _stored(data: str, split: str, index: int):
    from usn_drake.data.dataset import load_split

    if (data, split) not in _SPLITS:
        _SPLITS[(data, split)] = load_split(Path(data), split)
    s = _SPLITS[(data, split)]
    return s.unpack("inputs", index), s.unpack("targets", index)
