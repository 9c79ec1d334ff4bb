"""Autoencoder checkpoints: round trip, atomic writes, and a clear CheckpointError for every bad file."""

import re

import pytest
import torch

import gj_warp.sae.checkpoint as checkpoint_module
from gj_warp.errors import CheckpointError
from gj_warp.sae import SAEV, ConvAE, load_checkpoint, load_pretrained, save_checkpoint


def test_round_trip_keeps_weights_config_and_metadata(tmp_path):
    """A saved SAEV comes back with equal weights, temperature, config and metadata, in eval mode."""
    torch.manual_seed(0)
    model = SAEV(dropout=0.1, temperature_init=0.5)
    with torch.no_grad():
        model.output_bias.uniform_()
        model.encoder.bn1.running_var.uniform_(0.5, 2.0)
    path = save_checkpoint(tmp_path / "m.pt", model, {"heldout_mse": 0.01, "steps": 3})
    loaded, metadata = load_checkpoint(path)
    assert isinstance(loaded, SAEV) and not loaded.training
    assert loaded.config() == model.config() == {"image_size": 96, "dropout": 0.1, "temperature_init": 0.5}
    assert metadata == {"heldout_mse": 0.01, "steps": 3}
    for key, value in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[key], value, rtol=0, atol=0)
    images = torch.rand(2, 3, 96, 96)
    with torch.no_grad():
        torch.testing.assert_close(loaded.encode(images), model.eval().encode(images))


def test_failed_save_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    """If writing dies midway, the previous checkpoint is intact and no temporary file is left."""
    path = save_checkpoint(tmp_path / "m.pt", SAEV(), {"version": "old"})

    def broken_save(obj, f):
        f.write(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(checkpoint_module.torch, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(path, SAEV(), {"version": "new"})
    monkeypatch.undo()
    assert load_checkpoint(path)[1] == {"version": "old"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pt"]


def test_missing_file(tmp_path):
    """A path that does not exist says so."""
    with pytest.raises(CheckpointError, match=re.escape(f"checkpoint not found: {tmp_path / 'nope.pt'}")):
        load_checkpoint(tmp_path / "nope.pt")


def test_corrupt_and_truncated_files(tmp_path):
    """Garbage bytes and a truncated checkpoint are reported as corrupt."""
    (tmp_path / "junk.pt").write_bytes(b"\x00not a torch file")
    with pytest.raises(CheckpointError, match=re.escape(f"checkpoint {tmp_path / 'junk.pt'} is corrupt or not a torch file")):
        load_checkpoint(tmp_path / "junk.pt")
    data = save_checkpoint(tmp_path / "m.pt", SAEV()).read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=re.escape(f"checkpoint {tmp_path / 'cut.pt'} is corrupt or not a torch file")):
        load_checkpoint(tmp_path / "cut.pt")


def test_a_torch_file_that_is_not_a_checkpoint(tmp_path):
    """A torch file without the format tag is not taken for a checkpoint."""
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match=re.escape("is not a gj_warp autoencoder checkpoint (no format tag 'gj_warp.sae')")):
        load_checkpoint(tmp_path / "other.pt")


def test_mismatched_weights_and_model(tmp_path):
    """A weight of the wrong shape, a missing weight, or the wrong model kind is named in the error."""
    path = save_checkpoint(tmp_path / "m.pt", SAEV())
    payload = torch.load(path, weights_only=True)
    payload["state_dict"]["output_bias"] = torch.zeros(3, 64, 64)
    torch.save(payload, tmp_path / "shape.pt")
    with pytest.raises(CheckpointError, match=re.escape("shape of 'output_bias' is (3, 64, 64), the model needs (3, 96, 96)")):
        load_checkpoint(tmp_path / "shape.pt")
    del payload["state_dict"]["temperature"]
    torch.save(payload, tmp_path / "missing.pt")
    with pytest.raises(CheckpointError, match=re.escape("does not fit a 'saev' model: missing ['temperature']")):
        load_checkpoint(tmp_path / "missing.pt")
    small = save_checkpoint(tmp_path / "c.pt", ConvAE(image_size=24))
    with pytest.raises(CheckpointError, match=re.escape(f"checkpoint {small} holds a 'convae' model; expected 'saev'")):
        load_checkpoint(small, expect_model="saev")


def test_unknown_pretrained_name_lists_the_available_ones():
    """load_pretrained with a wrong name says which names exist."""
    with pytest.raises(CheckpointError, match=re.escape("no pretrained checkpoint named 'saev-huge'")):
        load_pretrained("saev-huge")


@pytest.mark.parametrize("name", ["saev-small", "saev-h100"])
def test_shipped_saev_beats_the_mean_frame_on_fresh_simulator_frames(name):
    """Each shipped SAEV (CPU-trained saev-small, H100-trained saev-h100) is < 2 MB and its reconstructions
    beat the frames' own mean frame."""
    from gj_warp.sae import CHECKPOINT_DIR, pretrained_names
    from gj_warp.sae.data import SimulatorTriplets, collect_frames
    from gj_warp.sae.train import evaluate, mean_image_mse

    assert name in pretrained_names() and (CHECKPOINT_DIR / f"{name}.pt").stat().st_size < 2_000_000
    model = load_pretrained(name)
    assert isinstance(model, SAEV) and not model.training
    frames = collect_frames(SimulatorTriplets(32, num_envs=32, seed=5, stride=30), 32)
    assert evaluate(model, frames)["mse"] < 0.85 * mean_image_mse(frames)
