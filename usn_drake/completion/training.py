"""Training the completion networks: BCE on clamped outputs, Adam, resumable.

A run folder holds ``last.pt`` (model, optimiser, position in the epoch,
written atomically every ``checkpoint_every`` steps and at each epoch's end),
``best.pt`` (the best holdout-model Jaccard so far) and ``log.csv`` (one row per
epoch: losses, validation Jaccard on holdout views and holdout models, time,
throughput). Rerunning the same command resumes.

``init`` starts from the weights of an existing checkpoint (fine-tuning; its
network config is kept, with ``network`` overrides such as the dropout rate).
``input_dropout`` removes a random fraction (up to that value) of each
example's occupied input voxels at every step, so across epochs the network
never sees the same input twice; the camera effects that change the grid frame
(occlusion, viewpoint, scale) are rendered into the dataset (``data make
--augment``), since they cannot be applied to a fitted grid.
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from usn_drake.completion.checkpoints import CheckpointError, read_checkpoint, save_checkpoint
from usn_drake.completion.networks import build_network, count_parameters, set_mc_dropout
from usn_drake.data.dataset import SplitData, load_split
from usn_drake.fileio import write_atomically
from usn_drake.geometry.jaccard import jaccard_grids

EPS = 1e-6


@dataclass(frozen=True)
class TrainConfig:
    data: str
    out: str
    model: str = "usn"                 # "usn" | "va"
    network: dict | None = None        # network config overrides (e.g. {"width": 0.5})
    epochs: int = 5
    batch_size: int = 32
    lr: float = 1e-3
    seed: int = 0
    val_examples: int = 256            # per validation split, per epoch
    checkpoint_every: int = 100        # steps
    max_steps_per_epoch: int | None = None
    threads: int | None = None
    device: str = "auto"
    init: str | None = None            # checkpoint to fine-tune from (weights and network config)
    input_dropout: float = 0.0         # up to this fraction of occupied input voxels dropped per example
    lr_schedule: str = "constant"      # "constant" | "cosine" (lr to lr * lr_final_fraction over all epochs)
    lr_final_fraction: float = 0.05


def learning_rate(config: TrainConfig, epoch: int, step: int, steps_per_epoch: int) -> float:
    """The step's learning rate; a function of the position alone, so a resumed run continues the curve.

    Cosine decay over the whole run lets a long fine-tune settle instead of hovering at the
    starting rate (a constant-rate fine-tune was still noisy after 4 epochs).
    """
    if config.lr_schedule == "constant":
        return config.lr
    if config.lr_schedule != "cosine":
        raise ValueError(f"lr_schedule must be 'constant' or 'cosine', got {config.lr_schedule!r}")
    # The last step runs at the floor: position over (steps - 1), so a short run still gets there
    # (a one-step run has no curve and stays at lr).
    progress = min(1.0, (epoch * steps_per_epoch + step) / max(1, config.epochs * steps_per_epoch - 1))
    floor = config.lr * config.lr_final_fraction
    return floor + 0.5 * (config.lr - floor) * (1.0 + math.cos(math.pi * progress))


SCHEDULE_FIELDS = ("lr", "lr_final_fraction", "epochs", "batch_size", "max_steps_per_epoch")


def _check_schedule_resumes(last: Path, saved: dict, config: TrainConfig) -> None:
    """A cosine run's curve is fixed by its length and rates: resuming it with others would jump
    the learning rate (e.g. one more epoch puts the end of the curve back near its middle)."""
    if saved.get("lr_schedule") != "cosine":
        return   # a constant rate can go on under any schedule
    changed = [f for f in ("lr_schedule", *SCHEDULE_FIELDS) if saved.get(f) != getattr(config, f)]
    if changed:
        raise CheckpointError(
            f"{last}: a cosine-schedule run; resuming it with other {', '.join(changed)} would jump its "
            f"learning rate (it had {', '.join(f'{f}={saved.get(f)!r}' for f in changed)}); "
            "use the same options, or a new --out with --init")


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def batch_tensor(data: SplitData, which: str, index: np.ndarray, device: torch.device) -> torch.Tensor:
    grids = data.unpack(which, index)
    x = torch.from_numpy(grids).to(device=device, dtype=torch.float32).unsqueeze(1)
    # channels-last 3D lets oneDNN pick faster convolution kernels on the CPU (~15 %).
    return x.contiguous(memory_format=torch.channels_last_3d)


def augment_inputs(x: torch.Tensor, max_fraction: float, generator: torch.Generator) -> torch.Tensor:
    """Drop a random fraction in [0, ``max_fraction``) of every example's occupied voxels.

    Missing pixels thin the observed surface in the same way; occupied voxels
    are only ever removed, never added. ``x``: B x 1 x n^3 float occupancy."""
    if max_fraction <= 0:
        return x
    rate = torch.rand(x.shape[0], *([1] * (x.dim() - 1)), generator=generator) * max_fraction
    keep = (torch.rand(x.shape, generator=generator) >= rate).to(device=x.device, dtype=x.dtype)
    return (x * keep).contiguous(memory_format=torch.channels_last_3d)


def bce_clamped(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy on sigmoid outputs clamped away from 0 and 1."""
    return torch.nn.functional.binary_cross_entropy(pred.clamp(EPS, 1 - EPS), target)


@torch.no_grad()
def evaluate_split(model, data: SplitData, device: torch.device, limit: int | None = None,
                   samples: int = 0, batch_size: int = 32, seed: int = 0, indices: np.ndarray | None = None) -> dict:
    """Mean Jaccard (grids, threshold 0.5) and BCE on up to ``limit`` examples (evenly spaced,
    or of ``indices``).

    ``samples = 0``: deterministic (SN, or VA); ``samples = N``: MC-dropout mean of N."""
    pool = np.arange(len(data)) if indices is None else np.asarray(indices)
    n = len(pool) if limit is None else min(limit, len(pool))
    index = pool[np.linspace(0, len(pool) - 1, n).astype(int)] if n < len(pool) else pool
    set_mc_dropout(model, samples > 0)
    gen = torch.Generator(device="cpu").manual_seed(seed)
    jaccards, losses = [], []
    per = max(1, batch_size // max(1, samples))
    for start in range(0, n, per):
        idx = index[start:start + per]
        x = batch_tensor(data, "inputs", idx, device)
        y = batch_tensor(data, "targets", idx, device)
        if samples > 0:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(torch.randint(0, 2**31 - 1, (1,), generator=gen)))
                p = model(x.repeat_interleave(samples, 0)).view(len(idx), samples, *x.shape[1:]).mean(1)
        else:
            p = model(x)
        losses.append(float(bce_clamped(p, y)) * len(idx))
        pn, yn = p.cpu().numpy()[:, 0], y.cpu().numpy()[:, 0] > 0.5
        jaccards += [jaccard_grids(pn[i], yn[i]) for i in range(len(idx))]
    return {"jaccard": float(np.mean(jaccards)), "bce": float(np.sum(losses) / n), "examples": n}


def holdout_subsets(names: list[str]) -> dict[str, np.ndarray]:
    """Holdout-model example indices of the YCB objects, of the holdout-only families and of
    the user's own meshes."""
    from usn_drake.data.catalog import object_source
    from usn_drake.data.procedural import HOLDOUT_FAMILIES, parse_procedural_name

    sources = [object_source(n) for n in names]
    ycb = [i for i, s in enumerate(sources) if s == "ycb"]
    unseen = [i for i, (n, s) in enumerate(zip(names, sources)) if s == "procedural"
              and parse_procedural_name(n).family in HOLDOUT_FAMILIES]
    own = [i for i, s in enumerate(sources) if s == "mesh"]
    return {k: np.array(v) for k, v in (("holdout_ycb", ycb), ("holdout_unseen_family", unseen),
                                        ("holdout_own_meshes", own)) if v}


def _write_log(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    buf = io.StringIO()
    # A resumed run may log columns its first epochs did not (every key, first seen first).
    writer = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for row in rows for k in row)), restval="")
    writer.writeheader()
    writer.writerows(rows)
    write_atomically(path, buf.getvalue())


@dataclass
class _TrainingRun:
    """A run's model and optimiser and where it stands: the next epoch and step, the log so far
    and the best holdout-model Jaccard. ``last.pt`` keeps all of it, with the RNG state, so that
    a rerun of the same command goes on where this one stopped."""

    config: TrainConfig
    model: torch.nn.Module
    optimiser: torch.optim.Optimizer
    last: Path
    epoch: int = 0
    step_in_epoch: int = 0
    rows: list[dict] = field(default_factory=list)
    best: float = -1.0
    n_params: int = 0

    def resume(self) -> None:
        """Go on from ``last.pt``: the same model kind, and a cosine schedule's own curve."""
        record = read_checkpoint(self.last)
        config = self.config
        if record.get("train_config", {}).get("model") != config.model:
            raise ValueError(f"{self.last}: a {record.get('kind')} run; use another --out for {config.model}")
        _check_schedule_resumes(self.last, record.get("train_config", {}), config)
        self.model.load_state_dict(record["state_dict"])
        self.optimiser.load_state_dict(record["optimizer"])
        self.epoch, self.step_in_epoch = record["epoch"], record["step_in_epoch"]
        self.rows, self.best = record["log"], record["best"]
        torch.set_rng_state(record["torch_rng"])
        print(f"resuming {self.last}: epoch {self.epoch + 1}, step {self.step_in_epoch}")

    def checkpoint(self, epoch: int, step: int) -> None:
        """Write ``last.pt`` (atomically) as at ``step`` of ``epoch``."""
        save_checkpoint(self.last, self.model, meta={"parameters": self.n_params}, extra={
            "optimizer": self.optimiser.state_dict(), "epoch": epoch, "step_in_epoch": step, "log": self.rows,
            "best": self.best, "torch_rng": torch.get_rng_state(), "train_config": asdict(self.config)})


def train(config: TrainConfig, progress: bool = True) -> dict:
    """Train (or resume) a network; returns a summary with the final validation numbers."""
    if config.threads:
        torch.set_num_threads(config.threads)
    device = _device(config.device)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    train_data = load_split(Path(config.data), "train")
    val = {s: load_split(Path(config.data), s) for s in ("holdout_view", "holdout_model")}

    torch.manual_seed(config.seed)
    model = _initial_model(config).to(device, memory_format=torch.channels_last_3d)
    run = _TrainingRun(config, model, torch.optim.Adam(model.parameters(), lr=config.lr), out / "last.pt")
    if run.last.exists():
        run.resume()
    steps_per_epoch = (len(train_data) + config.batch_size - 1) // config.batch_size
    if config.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, config.max_steps_per_epoch)
    run.n_params = count_parameters(model)

    while run.epoch < config.epochs:
        seen, loss_sum, wall = _train_epoch(run, train_data, device, steps_per_epoch, progress)
        metrics = _validate(model, val, device, config.val_examples)
        row = _epoch_row(run.epoch, metrics, loss_sum / max(seen, 1), run.optimiser.param_groups[0]["lr"], wall,
                         seen)
        run.rows.append(row)
        print("  ".join(f"{k} {v}" for k, v in row.items()), flush=True)
        run.epoch, run.step_in_epoch = run.epoch + 1, 0
        if row["holdout_model_jaccard"] > run.best:
            run.best = row["holdout_model_jaccard"]
            save_checkpoint(out / "best.pt", model, meta={"epoch": run.epoch, **row, "parameters": run.n_params})
        run.checkpoint(run.epoch, 0)
        _write_log(out / "log.csv", run.rows)
    return {"epochs": run.epoch, "log": run.rows, "best_holdout_model_jaccard": run.best, "parameters": run.n_params,
            "device": str(device)}


def _initial_model(config: TrainConfig) -> torch.nn.Module:
    """A new network, or (``init``) one with an existing checkpoint's weights and network config,
    ``network``'s overrides applied."""
    network = dict(config.network or {})
    init_state = None
    if config.init:
        init_record = read_checkpoint(config.init)
        if init_record.get("kind") != config.model:
            raise CheckpointError(f"{config.init}: holds a {init_record.get('kind')!r} network, not {config.model!r}")
        network = {**init_record["config"], **network}
        init_state = {k: v.float() if v.is_floating_point() else v for k, v in init_record["state_dict"].items()}
    model = build_network(config.model, network)
    if init_state is not None:
        model.load_state_dict(init_state)
    return model


def _train_epoch(run: _TrainingRun, train_data: SplitData, device: torch.device, steps_per_epoch: int,
                 progress: bool) -> tuple[int, float, float]:
    """The rest of the current epoch's steps, checkpointed every ``checkpoint_every``; returns the
    examples seen, their summed loss and the wall-clock seconds.

    The order and the input-dropout masks come from the seed and the epoch alone, so a resumed
    epoch goes through the same batches (drawing its masks afresh)."""
    from tqdm import tqdm

    config, epoch, model, optimiser = run.config, run.epoch, run.model, run.optimiser
    order = np.random.default_rng([config.seed, epoch]).permutation(len(train_data))
    aug_gen = torch.Generator().manual_seed(config.seed * 1_000_003 + epoch)
    model.train()
    t0, seen, loss_sum = time.perf_counter(), 0, 0.0
    bar = tqdm(total=steps_per_epoch, initial=run.step_in_epoch, desc=f"{config.model} epoch {epoch + 1}",
               unit="step", disable=not progress)
    for step in range(run.step_in_epoch, steps_per_epoch):
        idx = np.sort(order[step * config.batch_size:(step + 1) * config.batch_size])
        x = augment_inputs(batch_tensor(train_data, "inputs", idx, device), config.input_dropout, aug_gen)
        y = batch_tensor(train_data, "targets", idx, device)
        rate = learning_rate(config, epoch, step, steps_per_epoch)
        for group in optimiser.param_groups:
            group["lr"] = rate
        loss = bce_clamped(model(x), y)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        seen += len(idx)
        loss_sum += loss.item() * len(idx)
        bar.update(1)
        bar.set_postfix(loss=f"{loss.item():.4f}")
        if (step + 1) % config.checkpoint_every == 0:
            run.checkpoint(epoch, step + 1)
    bar.close()
    return seen, loss_sum, time.perf_counter() - t0


def _validate(model, val: dict[str, SplitData], device: torch.device, limit: int) -> dict[str, dict]:
    """Each validation split on up to ``limit`` examples, and the holdout objects the station meets
    and the shapes never trained on, each group in full."""
    metrics = {s: evaluate_split(model, d, device, limit=limit) for s, d in val.items()}
    for group, idx in holdout_subsets(val["holdout_model"].object_names).items():
        metrics[group] = evaluate_split(model, val["holdout_model"], device, indices=idx)
    return metrics


def _epoch_row(epoch: int, metrics: dict[str, dict], train_bce: float, lr: float, wall: float, seen: int) -> dict:
    """log.csv's row for the epoch just trained (``epoch`` counted from 0)."""
    return {"epoch": epoch + 1, "train_bce": round(train_bce, 5),
            "holdout_view_bce": round(metrics["holdout_view"]["bce"], 5),
            "holdout_view_jaccard": round(metrics["holdout_view"]["jaccard"], 4),
            "holdout_model_bce": round(metrics["holdout_model"]["bce"], 5),
            "holdout_model_jaccard": round(metrics["holdout_model"]["jaccard"], 4),
            **{f"{g}_jaccard": round(metrics[g]["jaccard"], 4) for g in ("holdout_ycb", "holdout_unseen_family",
                                                                         "holdout_own_meshes") if g in metrics},
            "lr_end": float(f"{lr:.3g}"),
            "epoch_wall_s": round(wall, 1), "train_examples_per_s": round(seen / max(wall, 1e-9), 1)}
