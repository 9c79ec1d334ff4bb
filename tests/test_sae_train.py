"""The autoencoder training loop: checkpoints, early stopping, the time budget, NaN guard, the full run."""

import dataclasses
import math
import re

import pytest
import torch

import gj_warp.sae.train as train_module
from gj_warp.errors import ConfigError, TrainingError
from gj_warp.sae import SAEV, load_checkpoint
from gj_warp.sae.data import SyntheticBlobs, collect_frames, load_frames
from gj_warp.sae.run import run_training
from gj_warp.sae.train import SAETrainConfig, evaluate, mean_image_mse, train


@pytest.fixture(autouse=True)
def one_cpu_thread():
    """One intra-op thread: on a busy 2-core machine two OpenMP threads spin and run ~5x slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny(**changes) -> SAETrainConfig:
    base = dict(source="synthetic", image_size=24, steps=6, batch_size=4, eval_every=3, heldout_triplets=6,
                device="cpu", learning_rate=3e-3)
    return SAETrainConfig(**{**base, **changes})


def blobs(cfg):
    return SyntheticBlobs(cfg.batch_size, 24, seed=0), collect_frames(SyntheticBlobs(6, 24, seed=9), 6)


def test_train_keeps_the_best_model_and_checkpoints_it(tmp_path):
    """History has one row per evaluation; the returned model and the checkpoint hold the best weights."""
    cfg = tiny()
    source, heldout = blobs(cfg)
    result = train(cfg, source, heldout, tmp_path / "best.pt", {"note": "x"})
    assert [h["step"] for h in result.history] == [3, 6] and result.stop_reason == "steps"
    best = min(result.history, key=lambda h: h["heldout_loss"])
    assert result.best_step == best["step"] and result.best_heldout["mse"] == pytest.approx(best["heldout_mse"])
    loaded, metadata = load_checkpoint(tmp_path / "best.pt")
    assert metadata["note"] == "x" and metadata["step"] == result.best_step
    for key, value in result.model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[key], value)
    assert evaluate(result.model, heldout)["mse"] == pytest.approx(best["heldout_mse"], rel=1e-5)
    assert result.train_triplets_per_second > 0


def test_output_bias_starts_at_the_mean_frame(monkeypatch):
    """Before the first step, SAEV's output bias is the mean frame t of the first batch."""
    cfg = tiny(steps=1, eval_every=1)
    source, heldout = blobs(cfg)
    first = SyntheticBlobs(cfg.batch_size, 24, seed=0).sample().network_images()[1].mean(0)
    seen = {}
    original = SAEV.loss

    def spy(self, triplet):
        seen.setdefault("bias", self.output_bias.detach().clone())
        return original(self, triplet)

    monkeypatch.setattr(SAEV, "loss", spy)
    train(cfg, source, heldout)
    torch.testing.assert_close(seen["bias"], first)


def test_early_stopping_after_patience(monkeypatch):
    """With a held-out loss that only rises, training stops after `patience` evaluations past the first."""
    losses = iter([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    monkeypatch.setattr(train_module, "evaluate", lambda model, heldout: {"loss": next(losses), "mse": 0.1})
    cfg = tiny(steps=100, eval_every=1, patience=2)
    result = train(cfg, *blobs(cfg))
    assert result.stop_reason == "patience" and result.steps_done == 3 and result.best_step == 1


def test_time_budget_stops_cleanly():
    """A budget already spent stops after the first step, evaluated, with reason 'time'."""
    cfg = tiny(steps=100, eval_every=50, max_minutes=1e-9)
    result = train(cfg, *blobs(cfg))
    assert result.stop_reason == "time" and result.steps_done == 1 and [h["step"] for h in result.history] == [1]


def test_non_finite_loss_is_a_training_error(monkeypatch):
    """A NaN loss is reported with its step instead of silently corrupting the weights."""
    original = SAEV.loss

    def poisoned(self, triplet):
        loss, metrics = original(self, triplet)
        return loss * float("nan"), {**metrics, "loss": metrics["loss"] * float("nan")}

    monkeypatch.setattr(SAEV, "loss", poisoned)
    cfg = tiny(steps=20, eval_every=20)
    with pytest.raises(TrainingError, match=re.escape("non-finite training loss at step 10: {'loss': nan, 'mse': nan")):
        train(cfg, *blobs(cfg))


def test_bad_config_values_name_the_field():
    """Out-of-range options are rejected with the field, the value and what is allowed."""
    with pytest.raises(ConfigError, match=re.escape("SAETrainConfig.batch_size = 0 is out of range; allowed: integers in [1, 65,536]")):
        SAETrainConfig(batch_size=0)
    with pytest.raises(ConfigError, match=re.escape("SAETrainConfig.learning_rate = 0.0 is out of range; allowed: (0, 1]")):
        SAETrainConfig(learning_rate=0.0)
    with pytest.raises(ConfigError, match=re.escape("SAETrainConfig.model = 'pca' is not allowed")):
        SAETrainConfig(model="pca")


def test_mean_image_mse_by_hand():
    """Two frames t, all 0 and all 255: the mean frame is 0.5 and its MSE 0.25."""
    frames = collect_frames(SyntheticBlobs(2, 16, seed=0), 2)
    frames.images[1, 0] = 0
    frames.images[1, 1] = 255
    assert mean_image_mse(frames) == pytest.approx(0.25)


def test_full_run_writes_checkpoint_figures_heldout_and_results(tmp_path):
    """run_training on the simulator (tiny images) leaves a loadable checkpoint, two PNGs, the .npz and (--record) a
    RESULTS section."""
    cfg = SAETrainConfig(image_size=24, steps=2, batch_size=4, eval_every=1, heldout_triplets=4, num_envs=4, stride=2,
                         device="cpu", output_dir=str(tmp_path / "run"), export_heldout=True, record=True)
    summary = run_training(cfg, command="pytest", results_path=tmp_path / "RESULTS.md", progress=False)
    model, metadata = load_checkpoint(summary["checkpoint"])
    assert isinstance(model, SAEV) and metadata["command"] == "pytest"
    for figure in summary["figures"].values():
        assert open(figure, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    assert load_frames(tmp_path / "run" / "heldout.npz").batch_size == 4
    text = (tmp_path / "RESULTS.md").read_text()
    assert "<!-- BEGIN sae-saev -->" in text and "held-out reconstruction MSE" in text and "nearest point" in text
    assert [row["human"] for row in summary["tracking"]] == [0, 1]


def test_a_run_without_record_leaves_results_md_alone(tmp_path):
    """Without --record (SAETrainConfig.record) a run writes no RESULTS.md section: the recorded file keeps its bytes."""
    results = tmp_path / "RESULTS.md"
    results.write_text("<!-- BEGIN sae-saev -->\nrecorded\n<!-- END sae-saev -->\n")
    before = results.read_bytes()
    cfg = SAETrainConfig(image_size=24, steps=1, batch_size=4, eval_every=1, heldout_triplets=4, num_envs=4, stride=2,
                         device="cpu", output_dir=str(tmp_path / "run"))
    run_training(cfg, command="pytest", results_path=results, progress=False)
    assert results.read_bytes() == before


def test_a_run_onto_an_existing_checkpoint_is_refused_unless_overwrite(tmp_path):
    """run_training refuses, before training, a checkpoint path that already holds one; --overwrite replaces it."""
    existing = tmp_path / "saev.pt"
    existing.write_bytes(b"an earlier run's weights")
    cfg = SAETrainConfig(image_size=24, steps=1, batch_size=4, eval_every=1, heldout_triplets=4, num_envs=4, stride=2,
                         device="cpu", output_dir=str(tmp_path / "run"), checkpoint_path=str(existing))
    with pytest.raises(ConfigError) as err:
        run_training(cfg, results_path=None, progress=False)
    assert str(err.value) == (f"{existing} already holds a checkpoint; pass --overwrite to replace it "
                              "(SAETrainConfig.overwrite), or another --checkpoint-path or --output-dir")
    assert existing.read_bytes() == b"an earlier run's weights" and not (tmp_path / "run").exists()
    summary = run_training(dataclasses.replace(cfg, overwrite=True), results_path=None, progress=False)
    assert isinstance(load_checkpoint(summary["checkpoint"])[0], SAEV)


def test_the_smallest_image_size_allowed_trains_to_a_finite_loss(tmp_path):
    """16-pixel frames are refused for saev (its presence is 0/0 on 2x2 maps: every such run ended in 'non-finite
    training loss'); 17, the minimum now, trains 20 steps to a finite held-out loss; convae keeps 16."""
    with pytest.raises(ConfigError, match=re.escape(
            "SAETrainConfig.image_size = 16 is out of range; allowed: integers in [17, 1024] for model 'saev'")):
        SAETrainConfig(image_size=16)
    SAETrainConfig(model="convae", image_size=16)
    cfg = SAETrainConfig(image_size=17, steps=20, batch_size=4, eval_every=10, heldout_triplets=4, num_envs=4, stride=2,
                         device="cpu", output_dir=str(tmp_path / "run"))
    summary = run_training(cfg, results_path=None, progress=False)
    assert math.isfinite(summary["heldout"]["loss"])


def test_sae_counts_have_upper_bounds_and_the_held_frames_a_memory_bound():
    """steps past 1e8 and a held-out set of 1e6 96x96 triplets (78 GiB) are refused naming the field or the size."""
    with pytest.raises(ConfigError, match=re.escape(
            "SAETrainConfig.steps = 1000000000 is out of range; allowed: integers in [1, 100,000,000]")):
        SAETrainConfig(steps=10**9)
    with pytest.raises(ConfigError, match=re.escape(
            "SAETrainConfig: 1000000 held-out and 64 batch triplets of 96x96 frames need 77.3 GiB at once; allowed: "
            "16 GiB (fewer triplets or smaller frames)")):
        SAETrainConfig(heldout_triplets=10**6)
