"""Checkpoint files: one dict with the network kind, its config, weights and metadata.

Shipped checkpoints store half-precision weights (they load back into float32
networks); training checkpoints also carry the optimiser and progress so a
run resumes where it stopped. Every file is written atomically.
"""

from __future__ import annotations

import io
from pathlib import Path

import torch
from torch import nn

from usn_drake.completion.networks import NETWORKS, build_network, config_dict
from usn_drake.errors import CheckpointError  # noqa: F401 (re-exported)
from usn_drake.fileio import write_atomically

FORMAT = "usn_drake.completion"
VERSION = 1


def kind_of(model: nn.Module) -> str:
    for kind, (cls, _) in NETWORKS.items():
        if isinstance(model, cls):
            return kind
    raise TypeError(f"not a completion network: {type(model).__name__}")


def save_checkpoint(path: str | Path, model: nn.Module, meta: dict | None = None, half: bool = False,
                    extra: dict | None = None) -> Path:
    state = {k: (v.half() if half and v.is_floating_point() else v).detach().cpu().clone()
             for k, v in model.state_dict().items()}
    record = {"format": FORMAT, "version": VERSION, "kind": kind_of(model), "config": config_dict(model),
              "state_dict": state, "meta": dict(meta or {}), **(extra or {})}
    buf = io.BytesIO()
    torch.save(record, buf)
    return write_atomically(path, buf.getvalue())


def read_checkpoint(path: str | Path) -> dict:
    """The raw record, checked for format; raises CheckpointError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    try:
        record = torch.load(path, map_location="cpu", weights_only=True)  # never runs pickled code
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read the checkpoint ({exc.strerror or exc})") from None
    except Exception:
        # torch's own message is no help here: it advises weights_only=False, which would run the file's code.
        raise CheckpointError(f"{path}: not a readable checkpoint: not a usn-drake checkpoint, or a damaged one "
                              "(expected a .pt file written by `usn-drake train`)") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a usn_drake completion checkpoint")
    if record.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {record.get('version')} (this code reads {VERSION})")
    return record


def load_checkpoint(path: str | Path, expect_kind: str | None = None) -> tuple[nn.Module, dict]:
    """(network in float32, metadata). ``expect_kind`` ('usn' or 'va') guards against
    loading the wrong family."""
    record = read_checkpoint(path)
    kind = record.get("kind")
    if expect_kind is not None and kind != expect_kind:
        raise CheckpointError(f"{path}: holds a {kind!r} network, but {expect_kind!r} was asked for")
    try:
        model = build_network(kind, record["config"])
    except (ValueError, TypeError) as exc:
        raise CheckpointError(f"{path}: bad network config {record.get('config')}: {exc}") from None
    state = {k: v.float() if v.is_floating_point() else v for k, v in record["state_dict"].items()}
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0:3]
        raise CheckpointError(f"{path}: weights do not match the {kind} config {record['config']}: "
                              f"{' '.join(first)}") from None
    return model, record.get("meta", {})


def check_device(name: str) -> torch.device:
    """The torch device ``name`` (auto, cpu, cuda, cuda:N), refused with a clear message when this
    machine has no such device (torch would fail only once the network is built)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise CheckpointError(f"--device {name!r}: not a device (use auto, cpu, cuda or cuda:N)") from None
    if device.type == "cpu":
        return device
    if device.type != "cuda":
        raise CheckpointError(f"--device {name!r}: only auto, cpu and cuda are supported")
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if count == 0:
        raise CheckpointError(f"--device {name!r}: this machine has no CUDA device (use cpu or auto)")
    if device.index is not None and device.index >= count:
        raise CheckpointError(f"--device {name!r}: this machine has {count} CUDA device(s)")
    return device


def check_resume(out: str | Path, model: str, network: dict | None) -> None:
    """A training folder with ``last.pt`` resumes only the same network: refuse another ``--model``
    or network options before any work (and a corrupt ``last.pt``, naming it)."""
    last = Path(out) / "last.pt"
    if not last.exists():
        return
    record = read_checkpoint(last)
    config = record.get("train_config")
    if not isinstance(config, dict):
        raise CheckpointError(f"{last}: not a training checkpoint (no train_config); use another --out")
    if config.get("model") != model:
        raise CheckpointError(f"{last}: {out} holds a {config.get('model')!r} training run; --model {model} "
                              "cannot resume it (use another --out)")
    if (config.get("network") or None) != (network or None):
        raise CheckpointError(f"{last}: {out} was trained with network options {config.get('network')}, not "
                              f"{network}; use the same options to resume, or another --out")
