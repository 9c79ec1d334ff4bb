"""PPO checkpoints load with weights_only=True: a planted payload is refused without running, new checkpoints
hold nothing beyond tensors and plain Python values, and older ones (numpy RNG key as an array) resume exactly."""

import json
import pickle
import re

import numpy as np
import pytest
import torch

from gj_warp.errors import CheckpointError
from gj_warp.ppo.checkpoint import FORMAT, load_checkpoint
from gj_warp.ppo.point_env import PointGoalEnv
from gj_warp.ppo.trainer import train
from test_ppo_trainer import small_config, without_timing


class MarkerPayload:
    """Unpickling this creates the marker file: what a malicious .pt would do with os.system instead."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_payload_runs_under_plain_pickle(tmp_path):
    """The planted payload is live: plain unpickling creates the marker (so the refusal below means something)."""
    marker = tmp_path / "marker"
    pickle.loads(pickle.dumps(MarkerPayload(marker))).close()
    assert marker.exists()


@pytest.mark.parametrize("where", ["file", "run_dir", "resume"])
def test_planted_payload_is_refused_and_does_not_run(tmp_path, where):
    """A checkpoint whose config unpickles into code raises CheckpointError naming it; the marker is not created."""
    marker, run = tmp_path / "marker", tmp_path / "run"
    run.mkdir()
    path = run / "checkpoint.pt"
    torch.save({"format": FORMAT, "config": MarkerPayload(marker), "iteration": 1}, path)
    message = f"{path} refers to io.open, which no gj_warp PPO checkpoint holds; not loaded, since unpickling it could run code"
    with pytest.raises(CheckpointError, match=re.escape(message)):
        if where == "resume":
            train(small_config(tmp_path).replace(resume=str(run)), env=PointGoalEnv(16))
        else:
            load_checkpoint(path if where == "file" else run)
    assert not marker.exists()


def test_new_checkpoints_need_no_allow_list(tmp_path):
    """A trainer checkpoint (LSTM carry included) loads with torch.load(weights_only=True) and no safe globals."""
    train(small_config(tmp_path, iterations=1, lstm=8), env=PointGoalEnv(16))
    path = tmp_path / "run" / "checkpoint.pt"
    assert torch.serialization.get_unsafe_globals_in_checkpoint(path) == []
    name, key, *_ = torch.load(path, weights_only=True)["rng"]["numpy"]
    assert name == "MT19937" and len(key) == 624


def test_older_checkpoint_with_numpy_rng_array_resumes_exactly(tmp_path):
    """A checkpoint in the older layout (numpy's RNG key a uint32 array) loads and resumes like an uninterrupted run."""
    train(small_config(tmp_path / "whole"), env=PointGoalEnv(16, episode_steps=12))
    part = small_config(tmp_path / "part")
    train(part.replace(stop_after_iterations=2), env=PointGoalEnv(16, episode_steps=12))
    path = tmp_path / "part" / "run" / "checkpoint.pt"
    old = torch.load(path, weights_only=True)
    name, key, *rest = old["rng"]["numpy"]
    old["rng"]["numpy"] = (name, np.asarray(key, dtype=np.uint32), *rest)  # what np.random.get_state() returns
    torch.save(old, path)
    assert "numpy.ndarray" in torch.serialization.get_unsafe_globals_in_checkpoint(path)
    train(part.replace(resume=str(tmp_path / "part" / "run")), env=PointGoalEnv(16, episode_steps=12))
    read = lambda d: [json.loads(x) for x in (d / "run" / "metrics.jsonl").read_text().splitlines()]
    assert without_timing(read(tmp_path / "part")) == without_timing(read(tmp_path / "whole"))
    a, b = load_checkpoint(tmp_path / "whole" / "run"), load_checkpoint(tmp_path / "part" / "run")
    for name, tensor in a["agent"].items():
        assert torch.equal(tensor, b["agent"][name]), name
