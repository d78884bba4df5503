"""Shape-completion networks: USN (the paper's), SN (USN without test-time dropout), VA (Varley et al.).

All take a batch of 40^3 occupancy grids (B x 1 x 40 x 40 x 40, float) and
return per-voxel occupancy probabilities of the same shape.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

GRID = 40


@dataclass(frozen=True)
class USNConfig:
    """The paper's network at ``width = 1`` (~35.5 M parameters); ``width`` scales
    every channel count and the latent width."""

    width: float = 1.0
    latent: int = 2000
    dropout: float = 0.2
    negative_slope: float = 0.01

    def channels(self) -> tuple[int, int, int]:
        return tuple(max(1, round(c * self.width)) for c in (64, 128, 256))

    def hidden(self) -> int:
        return max(1, round(self.latent * self.width))


PAPER_USN = USNConfig()


class USN(nn.Module):
    """Encoder (Conv3d k4 s2: 40 -> 19 -> 8 -> 3), dense latent, U-Net decoder
    (ConvTranspose3d k4 s2: 3 -> 8 -> 19 -> 40, skips concatenated), sigmoid.

    Dropout follows every layer but the first and the last (6 places, as in the
    authors' code). BatchNorm after the first layer only. For MC-dropout keep
    the module in eval mode (BatchNorm frozen) and switch only the dropout
    layers to training mode: see ``set_mc_dropout``.
    """

    def __init__(self, config: USNConfig = PAPER_USN):
        super().__init__()
        self.config = config
        c1, c2, c3 = config.channels()
        act = lambda: nn.LeakyReLU(config.negative_slope)  # noqa: E731
        drop = lambda: nn.Dropout(config.dropout)  # noqa: E731
        self.enc1 = nn.Sequential(nn.Conv3d(1, c1, 4, 2), act(), nn.BatchNorm3d(c1))
        self.enc2 = nn.Sequential(nn.Conv3d(c1, c2, 4, 2), act(), drop())
        self.enc3 = nn.Sequential(nn.Conv3d(c2, c3, 4, 2), act(), drop())
        flat = c3 * 27
        self.latent = nn.Sequential(nn.Flatten(), nn.Linear(flat, config.hidden()), act(), drop(),
                                    nn.Linear(config.hidden(), flat), act(), drop())
        self.dec1 = nn.Sequential(nn.ConvTranspose3d(2 * c3, c2, 4, 2), act(), drop())
        self.dec2 = nn.Sequential(nn.ConvTranspose3d(2 * c2, c1, 4, 2, output_padding=1), act(), drop())
        self.dec3 = nn.ConvTranspose3d(2 * c1, 1, 4, 2)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        e1 = self.enc1(x)                    # 19^3
        e2 = self.enc2(e1)                   # 8^3
        e3 = self.enc3(e2)                   # 3^3
        z = self.latent(e3).view_as(e3)
        d1 = self.dec1(torch.cat([z, e3], 1))    # 8^3
        d2 = self.dec2(torch.cat([d1, e2], 1))   # 19^3
        return self.dec3(torch.cat([d2, e1], 1))  # 40^3

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(x))


@dataclass(frozen=True)
class VAConfig:
    """Varley et al. 2017: three Conv3d (k4, stride 1) each followed by 2x max-pooling,
    dense layers, a 64000-unit sigmoid output. ``filters = 64, hidden = (5000,)``
    is about the published size; the default is small enough to ship."""

    filters: int = 32
    hidden: tuple[int, ...] = (1000, 128)
    negative_slope: float = 0.01


class VA(nn.Module):
    def __init__(self, config: VAConfig = VAConfig()):
        super().__init__()
        self.config = config
        f = config.filters
        act = lambda: nn.LeakyReLU(config.negative_slope)  # noqa: E731
        # 40 -conv4-> 37 -pool-> 18 -conv4-> 15 -pool-> 7 -conv4-> 4 -pool-> 2
        self.features = nn.Sequential(
            nn.Conv3d(1, f, 4), act(), nn.MaxPool3d(2),
            nn.Conv3d(f, f, 4), act(), nn.MaxPool3d(2),
            nn.Conv3d(f, f, 4), act(), nn.MaxPool3d(2),
            nn.Flatten())
        layers, width = [], f * 8
        for h in config.hidden:
            layers += [nn.Linear(width, h), act()]
            width = h
        layers.append(nn.Linear(width, GRID ** 3))
        self.head = nn.Sequential(*layers)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x)).view(-1, 1, GRID, GRID, GRID)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(x))


NETWORKS = {"usn": (USN, USNConfig), "va": (VA, VAConfig)}


def build_network(kind: str, config: dict | None = None) -> nn.Module:
    """A network by kind ('usn' or 'va') from a config dict (as stored in checkpoints)."""
    if kind not in NETWORKS:
        raise ValueError(f"unknown network kind {kind!r} (known: {', '.join(NETWORKS)})")
    cls, cfg_cls = NETWORKS[kind]
    config = dict(config or {})
    if "hidden" in config and isinstance(config["hidden"], list):
        config["hidden"] = tuple(config["hidden"])
    return cls(cfg_cls(**config))


def config_dict(model: nn.Module) -> dict:
    return asdict(model.config)


def set_mc_dropout(model: nn.Module, enabled: bool) -> nn.Module:
    """Eval mode everywhere (BatchNorm uses its running statistics); dropout
    layers on only if ``enabled``: MC-dropout (USN) or deterministic (SN)."""
    model.eval()
    for m in model.modules():
        if isinstance(m, nn.Dropout):
            m.train(enabled)
    return model


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
