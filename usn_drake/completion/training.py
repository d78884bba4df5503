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
from dataclasses import asdict, dataclass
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


def train(config: TrainConfig, progress: bool = True) -> dict:
    """Train (or resume) a network; returns a summary with the final validation numbers."""
    from tqdm import tqdm

    if config.threads:
        torch.set_num_threads(config.threads)
    device = _device(config.device)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    train_data = load_split(Path(config.data), "train")
    val = {s: load_split(Path(config.data), s) for s in ("holdout_view", "holdout_model")}

    torch.manual_seed(config.seed)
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
    model = model.to(device, memory_format=torch.channels_last_3d)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    epoch, step_in_epoch, rows, best = 0, 0, [], -1.0
    last = out / "last.pt"
    if last.exists():
        record = read_checkpoint(last)
        if record.get("train_config", {}).get("model") != config.model:
            raise ValueError(f"{last}: a {record.get('kind')} run; use another --out for {config.model}")
        _check_schedule_resumes(last, record.get("train_config", {}), config)
        model.load_state_dict(record["state_dict"])
        optimiser.load_state_dict(record["optimizer"])
        epoch, step_in_epoch = record["epoch"], record["step_in_epoch"]
        rows, best = record["log"], record["best"]
        torch.set_rng_state(record["torch_rng"])
        print(f"resuming {last}: epoch {epoch + 1}, step {step_in_epoch}")

    steps_per_epoch = (len(train_data) + config.batch_size - 1) // config.batch_size
    if config.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, config.max_steps_per_epoch)
    n_params = count_parameters(model)

    def checkpoint(ep: int, step: int) -> None:
        save_checkpoint(last, model, meta={"parameters": n_params}, extra={
            "optimizer": optimiser.state_dict(), "epoch": ep, "step_in_epoch": step, "log": rows,
            "best": best, "torch_rng": torch.get_rng_state(), "train_config": asdict(config)})

    while epoch < config.epochs:
        order = np.random.default_rng([config.seed, epoch]).permutation(len(train_data))
        # Its own stream per epoch, from the seed (a resumed epoch draws its masks afresh).
        aug_gen = torch.Generator().manual_seed(config.seed * 1_000_003 + epoch)
        model.train()
        t0, seen, loss_sum = time.perf_counter(), 0, 0.0
        bar = tqdm(total=steps_per_epoch, initial=step_in_epoch, desc=f"{config.model} epoch {epoch + 1}",
                   unit="step", disable=not progress)
        for step in range(step_in_epoch, steps_per_epoch):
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
                checkpoint(epoch, step + 1)
        bar.close()
        wall = time.perf_counter() - t0
        metrics = {s: evaluate_split(model, d, device, limit=config.val_examples) for s, d in val.items()}
        # The holdout objects the station meets and the shapes never trained on, each in full.
        for group, idx in holdout_subsets(val["holdout_model"].object_names).items():
            metrics[group] = evaluate_split(model, val["holdout_model"], device, indices=idx)
        row = {"epoch": epoch + 1, "train_bce": round(loss_sum / max(seen, 1), 5),
               "holdout_view_bce": round(metrics["holdout_view"]["bce"], 5),
               "holdout_view_jaccard": round(metrics["holdout_view"]["jaccard"], 4),
               "holdout_model_bce": round(metrics["holdout_model"]["bce"], 5),
               "holdout_model_jaccard": round(metrics["holdout_model"]["jaccard"], 4),
               **{f"{g}_jaccard": round(metrics[g]["jaccard"], 4) for g in ("holdout_ycb", "holdout_unseen_family",
                                                                            "holdout_own_meshes") if g in metrics},
               "lr_end": float(f"{optimiser.param_groups[0]['lr']:.3g}"),
               "epoch_wall_s": round(wall, 1), "train_examples_per_s": round(seen / max(wall, 1e-9), 1)}
        rows.append(row)
        print("  ".join(f"{k} {v}" for k, v in row.items()), flush=True)
        epoch, step_in_epoch = epoch + 1, 0
        if row["holdout_model_jaccard"] > best:
            best = row["holdout_model_jaccard"]
            save_checkpoint(out / "best.pt", model, meta={"epoch": epoch, **row, "parameters": n_params})
        checkpoint(epoch, 0)
        _write_log(out / "log.csv", rows)
    return {"epochs": epoch, "log": rows, "best_holdout_model_jaccard": best, "parameters": n_params,
            "device": str(device)}
