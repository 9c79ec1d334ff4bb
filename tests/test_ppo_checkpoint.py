"""PPO checkpoints load with weights_only=True: a planted payload is refused without running, new checkpoints
hold nothing beyond tensors and plain Python values, older ones (numpy RNG key as an array) resume exactly, and
the trainer's Ctrl-C snapshot of a payload is a true copy."""

import json
import pickle
import re

import numpy as np
import pytest
import torch

from gj_warp.errors import CheckpointError
from gj_warp.ppo.checkpoint import FORMAT, load_checkpoint, snapshot
from gj_warp.ppo.run_log import without_timing
from gj_warp.ppo.trainer import train
from point_env import PointGoalEnv
from test_ppo_trainer import small_config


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


def test_snapshot_copies_what_later_updates_change_and_keeps_state_dict_metadata():
    """snapshot() gives deepcopy's values and types, a state_dict's _metadata, and no storage the payload shares."""
    net = torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(2))
    payload = {"agent": net.state_dict(), "rng": {"numpy": ("MT19937", list(range(624)), 5, 0, 0.0)},
               "env": {"pos": torch.arange(6.0).view(3, 2)[:, 1], "key": np.arange(4, dtype=np.uint32)},
               "carry": {"hidden": (torch.ones(2), None), "names": ["a", "b"]}, "iteration": 7, "wall_s": 1.5}
    copied = snapshot(payload)
    assert type(copied["agent"]) is type(payload["agent"])
    assert copied["agent"]._metadata == payload["agent"]._metadata and copied["agent"]._metadata
    assert copied["rng"] == payload["rng"] and copied["iteration"] == 7 and copied["carry"]["names"] == ["a", "b"]
    assert torch.equal(copied["env"]["pos"], torch.tensor([1.0, 3.0, 5.0]))
    with torch.no_grad():  # what the next iteration does: in-place updates of every tensor and array
        for tensor in (*payload["agent"].values(), payload["env"]["pos"], payload["carry"]["hidden"][0]):
            tensor.add_(100)
    payload["env"]["key"] += 100
    payload["rng"]["numpy"][1][0] = -1
    assert torch.equal(copied["env"]["pos"], torch.tensor([1.0, 3.0, 5.0]))
    assert torch.equal(copied["carry"]["hidden"][0], torch.ones(2)) and copied["carry"]["hidden"][1] is None
    assert copied["env"]["key"].tolist() == [0, 1, 2, 3] and copied["rng"]["numpy"][1][0] == 0
    assert torch.equal(copied["agent"]["1.running_var"], torch.ones(2))
    net.load_state_dict(copied["agent"])  # loads strictly, as a resume does
    assert torch.equal(net[1].num_batches_tracked, torch.tensor(0))


@pytest.fixture
def saved_run(tmp_path):
    """A 1-iteration run (16 envs, 32x32 networks) and its checkpoint's raw payload."""
    cfg = small_config(tmp_path, iterations=2).replace(stop_after_iterations=1)
    train(cfg, env=PointGoalEnv(16))
    run = tmp_path / "run"
    return cfg, run, torch.load(run / "checkpoint.pt", weights_only=False)


def test_weights_that_do_not_fit_their_config_are_one_checkpoint_error(saved_run):
    """A first layer saved 64 wide under a config of 32: resume and load_policy raise one CheckpointError line naming
    the tensor and both shapes (was torch's multi-line 'size mismatch' RuntimeError)."""
    from gj_warp.ppo.policy import load_policy

    cfg, run, payload = saved_run
    name = next(k for k, v in payload["agent"].items() if v.ndim == 2)
    shape = tuple(payload["agent"][name].shape)
    payload["agent"][name] = torch.zeros(64, shape[1])
    torch.save(payload, run / "checkpoint.pt")
    expected = (f"{run / 'checkpoint.pt'}: the saved weights do not fit the networks its config describes ({name} is "
                f"64x{shape[1]} in the file, {shape[0]}x{shape[1]} for the config); was the file edited, or copied from "
                "another run?")
    with pytest.raises(CheckpointError, match=re.escape(expected)):
        train(cfg.replace(resume=str(run)), env=PointGoalEnv(16))
    with pytest.raises(CheckpointError, match=re.escape(expected)):
        load_policy(run, PointGoalEnv(16))


def test_nan_weights_are_refused_at_load(saved_run):
    """A NaN in the saved policy: CheckpointError naming the tensor at load, not 'actions must be finite' later."""
    from gj_warp.ppo.policy import load_policy

    cfg, run, payload = saved_run
    name = next(iter(payload["agent"]))
    payload["agent"][name].view(-1)[0] = float("nan")
    torch.save(payload, run / "checkpoint.pt")
    expected = f"{run / 'checkpoint.pt'}: the saved weights hold NaN or infinite values ({name}); no policy can act"
    with pytest.raises(CheckpointError, match=re.escape(expected)):
        load_policy(run, PointGoalEnv(16))
    with pytest.raises(CheckpointError, match=re.escape(expected)):
        train(cfg.replace(resume=str(run)), env=PointGoalEnv(16))


def test_a_checkpoint_missing_a_config_field_is_refused(saved_run):
    """A saved config without ppo.gamma (or net.lstm_size) is refused naming it, not filled in with today's default."""
    _, run, payload = saved_run
    del payload["config"]["ppo"]["gamma"], payload["config"]["net"]["lstm_size"]
    torch.save(payload, run / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=re.escape(
            f"checkpoint {run / 'checkpoint.pt'}'s config lacks ppo.gamma, net.lstm_size (written by an older "
            "gj_warp, or edited); today's defaults could change the run silently, so it is not loaded")):
        load_checkpoint(run)


def test_a_checkpoint_from_before_a_behaviour_keeping_field_loads(saved_run):
    """A config saved before feature stacking and the stepwise LSTM replay existed loads with their defaults, which
    are what every run did then; each listed default is today's."""
    from gj_warp.ppo.checkpoint import ADDED_AS_BEFORE
    from gj_warp.ppo.config import NetConfig

    _, run, payload = saved_run
    for name in ("feature_stack", "feature_stack_stride", "lstm_replay"):
        del payload["config"]["net"][name]
    torch.save(payload, run / "checkpoint.pt")
    net = load_checkpoint(run)["config"].net
    assert (net.feature_stack, net.feature_stack_stride, net.lstm_replay) == (1, 1, "fused")
    assert all(getattr(NetConfig(), key.split(".")[1]) == value for key, value in ADDED_AS_BEFORE.items())
