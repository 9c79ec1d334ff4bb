"""Feature stacking (NetConfig.feature_stack): the stacked input against a hand-built reference, its refusals, and a
tiny stacked camera run that resumes exactly and evaluates."""

import dataclasses
import re

import numpy as np
import pytest
import torch

from gj_warp.errors import ConfigError
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.observations import ObservationTransform


def reference_stack(frames: np.ndarray, starts: list[int], stack: int, stride: int) -> np.ndarray:
    """For each step t: frames t, t − stride, ... of its own episode, the episode's first frame standing in for
    steps before it (frames [T, D], starts = steps that open an episode)."""
    out = []
    for t in range(len(frames)):
        first = max(s for s in starts if s <= t)
        out.append(np.concatenate([frames[max(first, t - j * stride)] for j in range(stack)]))
    return np.stack(out)


def test_stacked_input_is_the_current_and_strided_past_frames_of_the_same_episode():
    """stack 3, stride 2, one env over 9 steps with episodes opening at 0 and 5: frames t, t−2, t−4, clipped to the
    episode's first frame, and the two speeds appended once after them."""
    rng = np.random.default_rng(0)
    frames = rng.normal(size=(9, 4)).astype(np.float32)
    speeds = rng.normal(size=(9, 2)).astype(np.float32)
    transform = ObservationTransform(4 + 2, 2, encode=lambda obs: obs, stack=3, stride=2)
    assert (transform.input_dim, transform.history_length) == (3 * 4 + 2, 5)
    history = transform.initial_history(1, "cpu")
    got = [transform(torch.from_numpy(np.concatenate([frames[t], speeds[t]]))[None], history,
                     torch.tensor([1.0 if t in (0, 5) else 0.0])) for t in range(9)]
    got = torch.cat(got).numpy()
    np.testing.assert_array_equal(got[:, :12], reference_stack(frames, [0, 5], 3, 2))
    np.testing.assert_array_equal(got[:, 12:], speeds)
    # by hand, step 4: frames 4, 2, 0; step 6: frames 6, 5 (the episode's first), 5
    np.testing.assert_array_equal(got[4, :12], np.concatenate([frames[4], frames[2], frames[0]]))
    np.testing.assert_array_equal(got[6, :12], np.concatenate([frames[6], frames[5], frames[5]]))


def test_envs_keep_their_own_histories():
    """Resetting env 1 restarts its stack only; env 0's past frames stay."""
    transform = ObservationTransform(1, 0, encode=lambda obs: obs, stack=2, stride=1)
    history = transform.initial_history(2, "cpu")
    transform(torch.tensor([[1.0], [10.0]]), history, torch.ones(2))
    out = transform(torch.tensor([[2.0], [20.0]]), history, torch.tensor([0.0, 1.0]))
    assert out.tolist() == [[2.0, 1.0], [20.0, 20.0]]


def test_stacking_is_refused_where_it_cannot_work():
    """A final_obs bootstrap, a vector env and out-of-range sizes are refused with messages naming the field."""
    with pytest.raises(ConfigError, match=re.escape("NetConfig.feature_stack = 2 needs PPOConfig.truncation_bootstrap "
                                                    "= 'current_value' or 'none'")):
        TrainConfig(net=NetConfig(feature_stack=2), ppo=PPOConfig(truncation_bootstrap="final_obs"))
    with pytest.raises(ConfigError, match=re.escape("NetConfig.feature_stack = 17 is out of range; allowed: [1, 16]")):
        NetConfig(feature_stack=17)
    with pytest.raises(ConfigError, match=re.escape("NetConfig.feature_stack_stride = 0 is out of range")):
        NetConfig(feature_stack_stride=0)
    from gj_warp.env import GroupJoinEnv
    from gj_warp.ppo.observations import make_observation_transform

    env = GroupJoinEnv(TrainConfig().env.replace(num_envs=2), device="cpu")
    with pytest.raises(ConfigError, match=re.escape("the vector observation mode has none")):
        make_observation_transform(env, NetConfig(feature_stack=2))


def tiny_camera(out, encoder, iterations):
    from gj_warp.config import EnvConfig

    return TrainConfig(
        env=EnvConfig(num_envs=2, obs_mode="camera", episode_steps=12, camera_width=32, camera_height=32),
        ppo=PPOConfig(num_steps=8, num_minibatches=2, update_epochs=1, truncation_bootstrap="current_value"),
        net=NetConfig(hidden=(16,), encoder=encoder, feature_stack=3, feature_stack_stride=2),
        total_steps=2 * 8 * iterations, device="cpu", out=str(out), progress=False, best_every=0)


def test_a_stacked_camera_run_resumes_exactly_and_evaluates(tmp_path):
    """camera-only with 3 frames every 2 steps: the networks take 3 × 48 SAEV features, a run stopped after 2 of 4
    iterations and resumed equals the uninterrupted one, and its checkpoint evaluates as a policy."""
    from gj_warp.evaluation import evaluate
    from gj_warp.env import GroupJoinEnv
    from gj_warp.ppo.checkpoint import load_checkpoint
    from gj_warp.ppo.policy import load_policy
    from gj_warp.ppo.run_log import read_metrics, without_timing
    from gj_warp.ppo.trainer import train
    from gj_warp.sae import SAEV, save_checkpoint

    torch.manual_seed(0)
    encoder = str(save_checkpoint(tmp_path / "saev.pt", SAEV(image_size=32)))
    train(tiny_camera(tmp_path / "whole", encoder, 4))
    part = tiny_camera(tmp_path / "part", encoder, 4)
    train(part.replace(stop_after_iterations=2))
    train(part.replace(resume=str(tmp_path / "part")))
    assert without_timing(read_metrics(tmp_path / "part")) == without_timing(read_metrics(tmp_path / "whole"))
    a, b = load_checkpoint(tmp_path / "whole"), load_checkpoint(tmp_path / "part")
    assert a["agent"]["policy.body.0.weight"].shape == (16, 3 * 48)
    assert all(torch.equal(a["agent"][k], b["agent"][k]) for k in a["agent"])
    assert torch.equal(a["carry"]["feature_history"], b["carry"]["feature_history"])
    env = GroupJoinEnv(dataclasses.replace(part.env, num_envs=2), device="cpu")
    result = evaluate(env, load_policy(tmp_path / "whole", env), 2, seed=3)
    assert result.row()["episodes"] == 2
