"""Completion networks, MC-dropout sampler, checkpoints and training (small widths: fast)."""

import numpy as np
import pytest
import torch

from usn_drake.completion.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from usn_drake.completion.networks import PAPER_USN, USN, VA, USNConfig, VAConfig, count_parameters
from usn_drake.completion.sampler import ShapeCompleter, completion_meshes

SMALL = USNConfig(width=0.125)


def _input(seed=0):
    g = np.zeros((40, 40, 40), dtype=bool)
    g[12:28, 12:28, 10:14] = np.random.default_rng(seed).random((16, 16, 4)) > 0.3
    return g


def test_paper_configuration_size():
    n = count_parameters(USN(PAPER_USN))
    assert abs(n - 35.5e6) / 35.5e6 < 0.01


@pytest.mark.parametrize("net", [USN(SMALL), VA(VAConfig(filters=4, hidden=(16,)))], ids=["usn", "va"])
def test_output_shapes_and_range(net):
    with torch.no_grad():
        y = net.eval()(torch.rand(3, 1, 40, 40, 40))
    assert y.shape == (3, 1, 40, 40, 40)
    assert float(y.min()) >= 0 and float(y.max()) <= 1


def test_dropout_varies_samples_only_in_mc_mode():
    completer = ShapeCompleter(USN(SMALL), "usn")
    s = completer.sample_grid(_input(), 6, seed=1)
    assert s.shape == (6, 40, 40, 40)
    assert np.std(s, axis=0).max() > 1e-3  # each sample has its own masks
    np.testing.assert_array_equal(s, completer.sample_grid(_input(), 6, seed=1))  # same seed, same samples
    assert not np.array_equal(s, completer.sample_grid(_input(), 6, seed=2))
    sn = ShapeCompleter(completer.model, "sn")
    a, b = sn.sample_grid(_input(), 6, seed=1), sn.sample_grid(_input(), 6, seed=9)
    assert a.shape == (1, 40, 40, 40)  # deterministic: one sample
    np.testing.assert_array_equal(a, b)


def test_batchnorm_statistics_never_change_at_test_time():
    net = USN(SMALL)
    net.train()
    net(torch.rand(4, 1, 40, 40, 40))  # give the running stats non-default values
    before = {k: v.clone() for k, v in net.state_dict().items() if "running" in k}
    completer = ShapeCompleter(net, "usn")
    completer.sample_grid(_input(), 8, seed=0)
    after = {k: v for k, v in net.state_dict().items() if "running" in k}
    for k in before:
        assert torch.equal(before[k], after[k]), k
    assert not net.enc1[2].training  # BatchNorm in eval mode, dropout on
    assert all(m.training for m in net.modules() if isinstance(m, torch.nn.Dropout))


# Replaying one sample's masks alone must give the batched pass's output for that sample, up to
# float32 rounding through the network (batched and single convolutions sum in different orders:
# measured 6e-8 on probabilities); two samples of this small network differ by ~1e-2, so
# coupling between samples (BatchNorm in train mode, a mask shared across the batch) shows.
REPLAY_TOL = 1e-5   # probability


def test_one_batched_pass_matches_per_sample_masks():
    """The sampler's single batched forward pass equals N separate passes, each with the dropout
    masks its batch element drew: the samples are independent MC-dropout draws."""
    completer = ShapeCompleter(USN(SMALL), "usn")
    drops = [m for m in completer.model.modules() if isinstance(m, torch.nn.Dropout)]
    assert len(drops) == 6
    masks = {}

    def record(module, inputs, output):
        masks[module] = output != 0    # dropout zeroes dropped elements and rescales the rest
    handles = [m.register_forward_hook(record) for m in drops]
    samples = completer.sample_grid(_input(), 4, seed=3)
    for h in handles:
        h.remove()
    p = drops[0].p
    for m in drops:
        mask = masks[m]
        assert mask.shape[0] == 4
        n = mask[0].numel()
        assert abs(1 - float(mask.float().mean()) - p) < 5 * np.sqrt(p * (1 - p) / (4 * n))  # rate p
        assert float((mask[0] != mask[1]).float().mean()) > p * (1 - p)  # own masks (2p(1-p) expected)
    x = torch.from_numpy(_input().astype(np.float32))[None, None]
    for i in range(4):
        completer.model.eval()      # dropout off: the hooks put sample i's masks back instead
        handles = [m.register_forward_hook(lambda mod, inp, out, i=i: inp[0] * masks[mod][i:i + 1] / (1 - mod.p))
                   for m in drops]
        with torch.no_grad():
            alone = completer.model(x)[0, 0].numpy()
        for h in handles:
            h.remove()
        np.testing.assert_allclose(alone, samples[i], atol=REPLAY_TOL, rtol=0)
    assert np.abs(samples[0] - samples[1]).max() > 100 * REPLAY_TOL


def test_checkpoint_round_trip_half_precision(tmp_path):
    net = USN(SMALL)
    path = save_checkpoint(tmp_path / "usn.pt", net, meta={"note": "test"}, half=True)
    loaded, meta = load_checkpoint(path, expect_kind="usn")
    assert meta["note"] == "test"
    assert list(loaded.state_dict()) == list(net.state_dict())
    for (k, a), b in zip(net.state_dict().items(), loaded.state_dict().values()):
        assert b.dtype == a.dtype, k
        # Exactly the float16 rounding of each weight (relative error <= 2^-11), nothing more.
        expected = a.half().to(a.dtype) if a.is_floating_point() else a
        assert torch.equal(b, expected), k
    assert any(not torch.equal(a, b) for a, b in zip(net.state_dict().values(), loaded.state_dict().values()))


def test_bad_checkpoints_are_named(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(CheckpointError, match="corrupt.pt: not a readable checkpoint"):
        load_checkpoint(corrupt)
    va_path = save_checkpoint(tmp_path / "va.pt", VA(VAConfig(filters=4, hidden=(8,))))
    with pytest.raises(CheckpointError, match="holds a 'va' network"):
        load_checkpoint(va_path, expect_kind="usn")
    torch.save({"format": "usn_drake.completion", "version": 1, "kind": "usn", "config": {"width": 0.25},
                "state_dict": USN(SMALL).state_dict(), "meta": {}}, tmp_path / "mismatch.pt")
    with pytest.raises(CheckpointError, match="weights do not match"):
        load_checkpoint(tmp_path / "mismatch.pt")
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a usn_drake completion checkpoint"):
        load_checkpoint(tmp_path / "other.pt")


def test_completion_of_a_cloud_gives_meshes_in_its_frame():
    import trimesh

    from usn_drake.data.views import look_at, render_partial_view

    mesh = trimesh.creation.box(extents=[0.06, 0.06, 0.12])
    mesh.apply_translation([0.5, 0.1, 0.06])
    X_WC = look_at([0.5, -0.5, 0.4], [0.5, 0.1, 0.06])
    view = render_partial_view(mesh, X_WC)
    completion = ShapeCompleter(USN(SMALL), "usn").complete(view.points_W, X_WC[:3, :3], n_samples=3, seed=0)
    assert completion.samples.shape == (3, 40, 40, 40)
    assert completion.variance.shape == (40, 40, 40)
    mean_mesh, samples = completion_meshes(completion, view.points_W)
    assert len(samples) == 3
    # Observed points are trusted: every one lies inside the mean mesh (world frame) or within the
    # half-diagonal of its upsampled cell of the surface, even where this untrained network
    # predicts nothing.
    near = np.sqrt(3) * completion.frame.voxel_size / 4
    assert mean_mesh.is_watertight
    for m in (mean_mesh, *samples):
        _, gap, _ = trimesh.proximity.closest_point(m, view.points_W)
        assert np.all(m.contains(view.points_W) | (gap <= near))


def test_short_training_run_lowers_the_loss(tmp_path):
    from usn_drake.completion.checkpoints import CheckpointError
    from usn_drake.completion.training import TrainConfig, train
    from usn_drake.data.dataset import DatasetSpec, build_dataset

    spec = DatasetSpec(procedural_per_family=2, procedural_holdout_per_family=1, use_ycb=False, views_train=3,
                       views_holdout_view=1, views_holdout_model=1, shard_size=64)
    build_dataset(tmp_path / "ds", spec, workers=1, progress=False)
    config = TrainConfig(data=str(tmp_path / "ds"), out=str(tmp_path / "run"), model="usn",
                         network={"width": 0.125}, epochs=3, batch_size=8, lr=2e-3, val_examples=16, threads=2,
                         lr_schedule="cosine")
    result = train(config, progress=False)
    log = result["log"]
    assert len(log) == 3
    assert log[0]["lr_end"] > log[1]["lr_end"] > log[2]["lr_end"]      # the schedule reaches the optimiser
    assert log[-1]["train_bce"] < log[0]["train_bce"]
    assert (tmp_path / "run" / "log.csv").read_text().count("\n") == 4
    # A cosine run cannot be lengthened: its learning rate would jump back up the curve.
    with pytest.raises(CheckpointError, match="epochs"):
        train(TrainConfig(**{**config.__dict__, "epochs": 4}), progress=False)
    # A constant-rate run resumes: asking for one more epoch continues from the checkpoint.
    constant = TrainConfig(**{**config.__dict__, "out": str(tmp_path / "flat"), "epochs": 1,
                              "lr_schedule": "constant"})
    train(constant, progress=False)
    more = train(TrainConfig(**{**constant.__dict__, "epochs": 2}), progress=False)
    assert [r["epoch"] for r in more["log"]] == [1, 2]
    assert {r["lr_end"] for r in more["log"]} == {2e-3}
    model, _ = load_checkpoint(tmp_path / "run" / "best.pt", expect_kind="usn")
    assert isinstance(model, USN)


def test_input_dropout_only_removes_observed_voxels():
    from usn_drake.completion.training import augment_inputs

    x = torch.from_numpy(np.stack([_input(s) for s in range(8)])[:, None].astype(np.float32))
    out = augment_inputs(x, 0.5, torch.Generator().manual_seed(0))
    assert out.shape == x.shape
    assert torch.all(out <= x)                      # never adds a voxel
    kept = out.sum(dim=(1, 2, 3, 4)) / x.sum(dim=(1, 2, 3, 4))
    assert kept.min() > 0.45 and kept.max() < 1.0   # each example loses up to half, at its own rate
    assert kept.std() > 0.02
    assert torch.equal(augment_inputs(x, 0.0, torch.Generator()), x)


@pytest.mark.slow
def test_fine_tuning_starts_from_the_checkpoint_and_drops_inputs(tmp_path, monkeypatch):
    """``init`` loads the given weights (and config) before the first step; ``input_dropout``
    reaches every training batch."""
    from usn_drake.completion import training
    from usn_drake.completion.training import TrainConfig, train
    from usn_drake.data.dataset import DatasetSpec, build_dataset

    spec = DatasetSpec(procedural_per_family=1, procedural_holdout_per_family=1, use_ycb=False, views_train=1,
                       views_holdout_view=1, views_holdout_model=1, shard_size=64)
    build_dataset(tmp_path / "ds", spec, workers=1, progress=False)
    torch.manual_seed(5)
    start = USN(USNConfig(width=0.125, dropout=0.1))
    save_checkpoint(tmp_path / "init.pt", start)
    seen = []
    real = training.augment_inputs
    monkeypatch.setattr(training, "augment_inputs", lambda x, f, g: seen.append(f) or real(x, f, g))
    config = TrainConfig(data=str(tmp_path / "ds"), out=str(tmp_path / "run"), model="usn", epochs=1,
                         batch_size=8, lr=0.0, val_examples=4, threads=2, init=str(tmp_path / "init.pt"),
                         network={"dropout": 0.3}, input_dropout=0.1)
    train(config, progress=False)
    assert seen and set(seen) == {0.1}
    model, _ = load_checkpoint(tmp_path / "run" / "last.pt", expect_kind="usn")
    assert model.config.width == 0.125 and model.config.dropout == 0.3   # init's config, override applied
    # lr 0: Adam leaves the weights where init put them (BatchNorm's running statistics move).
    for (name, a), b in zip(model.named_parameters(), start.parameters()):
        assert torch.equal(a, b), name


def test_cosine_schedule_decays_to_its_floor_and_resumes_on_the_curve():
    from usn_drake.completion.training import TrainConfig, learning_rate

    config = TrainConfig(data="d", out="o", epochs=4, lr=1e-3, lr_schedule="cosine", lr_final_fraction=0.1)
    rates = [learning_rate(config, e, s, 10) for e in range(4) for s in range(10)]
    assert rates[0] == pytest.approx(1e-3)
    assert all(b < a for a, b in zip(rates, rates[1:]))             # strictly falling
    assert rates[-1] == pytest.approx(1e-4, rel=1e-9)               # the last step at lr * final fraction
    assert all(a + b == pytest.approx(1.1e-3) for a, b in zip(rates, rates[::-1]))   # symmetric about the middle
    two_steps = TrainConfig(data="d", out="o", epochs=2, lr=1e-3, lr_schedule="cosine", lr_final_fraction=0.1)
    assert [learning_rate(two_steps, e, 0, 1) for e in range(2)] == pytest.approx([1e-3, 1e-4])   # short runs too
    assert learning_rate(TrainConfig(data="d", out="o", lr=3e-4), 3, 7, 10) == 3e-4
    with pytest.raises(ValueError, match="lr_schedule"):
        learning_rate(TrainConfig(data="d", out="o", lr_schedule="step"), 0, 0, 10)


def test_training_log_keeps_columns_a_resumed_run_adds(tmp_path):
    from usn_drake.completion.training import _write_log

    _write_log(tmp_path / "log.csv", [{"epoch": 1, "bce": 0.5}, {"epoch": 2, "bce": 0.4, "lr_end": 1e-4}])
    lines = (tmp_path / "log.csv").read_text().splitlines()
    assert lines == ["epoch,bce,lr_end", "1,0.5,", "2,0.4,0.0001"]
