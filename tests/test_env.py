"""Contract and behaviour tests of GroupJoinEnv: formation, determinism, auto-reset, buffers, bad input."""

import re

import numpy as np
import pytest
import torch
import warp as wp

import reference

from gj_warp import ActionError, ConfigError, EnvConfig, GroupJoinEnv, StateError
from gj_warp.config import DEMO_STARTS
from gj_warp.policies import make_policy


def test_formation_holds_with_robot_far(device):
    """Two humans on the ring stay put for 300 steps while the robot is 20 m away."""
    env = GroupJoinEnv(EnvConfig(num_envs=1, episode_steps=1000), device=device)
    env.set_state(robot_pos=[[20.0, 0.0]], robot_vel=[[0.0, 0.0]], center=[[0.0, 0.0]],
                  human_pos=[[[1.0, 0.0], [-1.0, 0.0]]], human_vel=np.zeros((1, 2, 2)))
    zero = torch.zeros(1, 2, device=env.device)
    for _ in range(300):
        env.step(zero)
    np.testing.assert_allclose(env.state.human_pos[0].cpu().numpy(), [[1.0, 0.0], [-1.0, 0.0]], atol=1e-6)


def test_robot_pushes_human_off_ring_and_group_reforms(device):
    """A robot 1.0 m from a human pushes it off the ring; once the robot leaves, the humans re-form."""
    env = GroupJoinEnv(EnvConfig(num_envs=1, episode_steps=5000), device=device)
    env.set_state(robot_pos=[[2.0, 0.0]], robot_vel=[[0.0, 0.0]], center=[[0.0, 0.0]],
                  human_pos=[[[1.0, 0.0], [-1.0, 0.0]]], human_vel=np.zeros((1, 2, 2)))
    assert env.state.human_repulsion[0, 0] > 0
    zero = torch.zeros(1, 2, device=env.device)
    deviation = []
    for _ in range(60):
        env.step(zero)
        deviation.append(abs(float(env.state.human_pos[0, 0].norm()) - 1.0))
    # Repulsion pushes the human inward until it leaves the settled band, where cohesion pushes back:
    # it ends up held at the band's edge, 0.1 m off its ring position.
    assert max(deviation) > 0.1, f"human 0 should have left the settled band; max deviation {max(deviation):.3f} m"
    assert float(env.state.human_pos[0, 0, 0]) < 0.91
    # Park the robot far away (keeping the humans where they are) and let the group settle.
    env.set_state(robot_pos=[[20.0, 20.0]], robot_vel=[[0.0, 0.0]], reset_episode=False)
    for _ in range(600):
        env.step(zero)
    off_ring = (env.state.human_pos[0] - env.state.center[0]).norm(dim=1) - 1.0
    assert float(off_ring.abs().max()) < 0.1
    assert float(env.state.human_vel[0].norm(dim=1).max()) < 1e-3


def rollout_positions(env, steps, seed=0):
    policy = make_policy("random", env, seed=seed)
    env.reset(seed=seed)
    traj = []
    for _ in range(steps):
        env.step(policy())
        traj.append(torch.cat([env.state.robot_pos, env.state.human_pos.flatten(1)], 1).cpu().clone())
    return torch.stack(traj)


def test_same_seed_is_bit_identical(device):
    """Two envs with the same seed produce bit-identical trajectories, across auto-resets."""
    cfg = EnvConfig(num_envs=16, episode_steps=40)
    a = rollout_positions(GroupJoinEnv(cfg, device=device), 100)
    b = rollout_positions(GroupJoinEnv(cfg, device=device), 100)
    assert torch.equal(a, b)


def test_env_trajectory_independent_of_batch_size(device):
    """Env i's episodes (spawns included) are the same for N = 1, 7 and 64."""
    zero_runs = []
    for n in (1, 7, 64):
        env = GroupJoinEnv(EnvConfig(num_envs=n, episode_steps=25), device=device)
        env.reset(seed=11)
        policy = make_policy("straight", env)
        traj = []
        for _ in range(80):  # three auto-resets
            env.step(policy())
            traj.append(torch.cat([env.state.robot_pos[0], env.state.human_pos[0].flatten(), env.state.center[0]]).cpu().clone())
        zero_runs.append(torch.stack(traj))
    assert torch.equal(zero_runs[0], zero_runs[1]) and torch.equal(zero_runs[0], zero_runs[2])


def test_autoreset_touches_only_finished_envs_and_keeps_final_obs(device):
    """Ended envs restart in the same step with final_obs the true last obs; others step on untouched."""
    cfg = EnvConfig(num_envs=4, episode_steps=10)
    env = GroupJoinEnv(cfg, device=device)
    env.reset(seed=3)
    env.state.step[1] = 9  # env 1 truncates on the next step
    env.set_state(robot_pos=[[0.0, -1.003]], center=[[0.0, 0.0]], human_pos=[[[1.0, 0.0], [-1.0, 0.0]]],
                  robot_vel=[[0.0, 1.0]], env_ids=[2])  # env 2 succeeds on the next step
    before = {k: v.clone() for k, v in env.state.items()}
    expected = [reference.step({k: v[i].cpu().numpy() for k, v in before.items()}, np.zeros(2), cfg) for i in range(4)]
    obs, reward, terminated, truncated, info = env.step(torch.zeros(4, 2, device=env.device))
    assert terminated.tolist() == [False, False, True, False]
    assert truncated.tolist() == [False, True, False, False]
    for i in (1, 2):
        np.testing.assert_allclose(info["final_obs"][i].cpu().numpy(), expected[i][4], atol=1e-5)
        assert not np.allclose(obs[i].cpu().numpy(), expected[i][4], atol=1e-3), "ended envs hold a new episode"
        assert int(env.state.step[i]) == 0 and int(env.state.episode[i]) == int(before["episode"][i]) + 1
        assert not torch.equal(env.state.center[i], before["center"][i])
    for i in (0, 3):
        np.testing.assert_allclose(obs[i].cpu().numpy(), expected[i][4], atol=1e-5)
        assert int(env.state.episode[i]) == int(before["episode"][i])
        assert torch.equal(env.state.center[i], before["center"][i])
    assert bool(info["episode_success"][2]) and int(info["episode_length"][2]) == 1
    assert not bool(info["episode_success"][1]) and int(info["episode_length"][1]) == 10


def test_buffers_are_allocated_once_and_zero_copy(device):
    """step() returns the same tensors every time, and the Warp views share their memory."""
    env = GroupJoinEnv(EnvConfig(num_envs=3), device=device)
    obs0, *_ = env.reset(seed=0)
    out1 = env.step(torch.zeros(3, 2, device=env.device))
    out2 = env.step(torch.zeros(3, 2, device=env.device))
    for a, b in zip(out1[:4], out2[:4]):
        assert a.data_ptr() == b.data_ptr()
    assert obs0.data_ptr() == out1[0].data_ptr()
    assert wp.from_torch(env.state.robot_pos, dtype=wp.vec2).ptr == env.state.robot_pos.data_ptr()
    assert env._sim.human_pos.ptr == env.state.human_pos.data_ptr()
    assert env._out.obs.ptr == obs0.data_ptr()


def test_no_nan_after_many_random_steps(device):
    """Random actions for 2000 steps over 32 envs never produce a non-finite state or reward."""
    env = GroupJoinEnv(EnvConfig(num_envs=32, episode_steps=200), device=device)
    env.reset(seed=5)
    policy = make_policy("random", env, seed=5)
    for _ in range(2000):
        obs, reward, *_ = env.step(policy())
        assert bool(torch.isfinite(obs).all()) and bool(torch.isfinite(reward).all())


def test_spawn_respects_spec_ranges():
    """Spawns: C in [-6, 6]², humans on the ring, robot in [-9, 9]² at least 2.5 m from C, zero velocities."""
    env = GroupJoinEnv(EnvConfig(num_envs=512), device="cpu")
    env.reset(seed=9)
    s = env.state
    assert float(s.center.abs().max()) <= 6.0 and float(s.robot_pos.abs().max()) <= 9.0
    assert float((s.robot_pos - s.center).norm(dim=1).min()) >= 2.5
    ring = (s.human_pos - s.center[:, None]).norm(dim=2)
    torch.testing.assert_close(ring, torch.ones_like(ring), atol=1e-5, rtol=0)
    assert float(s.robot_vel.abs().max()) == 0.0 and float(s.human_vel.abs().max()) == 0.0


def test_demo_spawn_places_the_eight_starts():
    """spawn='demo' puts env i at demo start i % 8 with C = (0, 0) and humans at (±1, 0)."""
    env = GroupJoinEnv(EnvConfig(num_envs=9, spawn="demo"), device="cpu")
    env.reset(seed=0)
    want = np.array([DEMO_STARTS[i % 8] for i in range(9)], dtype=np.float32)
    np.testing.assert_allclose(env.state.robot_pos.numpy(), want)
    np.testing.assert_allclose(env.state.human_pos[0].numpy(), [[1.0, 0.0], [-1.0, 0.0]], atol=1e-6)


def test_reset_mask_restarts_only_masked_envs():
    """reset(mask=...) respawns the masked envs only."""
    env = GroupJoinEnv(EnvConfig(num_envs=4), device="cpu")
    env.reset(seed=1)
    before = env.state.center.clone()
    env.reset(mask=torch.tensor([False, True, False, False]))
    assert torch.equal(env.state.center[[0, 2, 3]], before[[0, 2, 3]])
    assert not torch.equal(env.state.center[1], before[1])


@pytest.mark.parametrize(
    "actions, message",
    [
        (np.zeros((2, 2), np.float32), "actions must be a torch.Tensor of shape (2, 2), dtype torch.float32, on cpu; got ndarray"),
        (torch.zeros(3, 2), "actions must have shape (2, 2); got (3, 2)"),
        (torch.zeros(2), "actions must have shape (2, 2); got (2,)"),
        (torch.zeros(2, 2, dtype=torch.float64), "actions must have dtype torch.float32; got torch.float64"),
        (torch.tensor([[0.0, float("nan")], [0.0, 0.0]]), "actions must be finite; 1 of 2 envs got NaN or inf (nothing was stepped)"),
        (torch.tensor([[float("inf"), 0.0], [0.0, -float("inf")]]), "actions must be finite; 2 of 2 envs got NaN or inf (nothing was stepped)"),
    ],
)
def test_bad_actions_raise_and_step_nothing(actions, message):
    """Wrong type, shape, dtype or non-finite actions raise ActionError and leave the state untouched."""
    env = GroupJoinEnv(EnvConfig(num_envs=2), device="cpu")
    env.reset(seed=0)
    before = {k: v.clone() for k, v in env.state.items()}
    with pytest.raises(ActionError, match=re.escape(message)):
        env.step(actions)
    for k, v in env.state.items():
        assert torch.equal(v, before[k]), k


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_wrong_device_and_deferred_nan():
    """On CUDA: CPU actions are refused; a NaN is refused on the device and reported without a per-step sync."""
    env = GroupJoinEnv(EnvConfig(num_envs=2), device="cuda:0")
    env.reset(seed=0)
    with pytest.raises(ActionError, match=re.escape("actions must be on device cuda:0; got cpu")):
        env.step(torch.zeros(2, 2))
    before = env.state.robot_pos.clone()
    env.step(torch.tensor([[float("nan"), 0.0], [0.0, 0.0]], device="cuda:0"))
    with pytest.raises(ActionError, match=re.escape("actions must be finite; a step received NaN or inf")):
        env.check_errors()
    assert torch.equal(env.state.robot_pos, before)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(num_humans=1), "EnvConfig.num_humans = 1 is out of range; allowed: [2, 8]"),
        (dict(num_envs=0), "EnvConfig.num_envs = 0 is out of range; allowed: [1, 16777216]"),
        (dict(obs_mode="lidar"), "EnvConfig.obs_mode = 'lidar' is not allowed; choose one of 'vector', 'camera', 'camera_speed'"),
        (dict(reward_preset="v9"), "EnvConfig.reward_preset = 'v9' is not allowed; choose one of 'polite', 'v0.2a', 'v0.1a', 'v0.2b'"),
        (dict(obs_frame="ego"), "EnvConfig.obs_frame = 'ego' is not allowed; choose one of 'world', 'robot'"),
        (dict(dt=-0.1), "EnvConfig.dt = -0.1 is out of range; allowed: (0, 0.1]"),
        (dict(episode_steps=2.5), "EnvConfig.episode_steps must be an integer, got 2.5"),
        (dict(min_start_distance=20.0), "EnvConfig.min_start_distance = 20.0 is out of range; allowed: [0, 13.5]"),
    ],
)
def test_bad_config_raises(kwargs, message):
    """EnvConfig rejects bad values with ConfigError naming the field, the value and the range."""
    with pytest.raises(ConfigError, match=re.escape(message)):
        EnvConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(robot_pos=np.zeros((2, 2))), "robot_pos must have shape (1, 2); got (2, 2)"),
        (dict(human_pos=np.zeros((1, 3, 2))), "human_pos must have shape (1, 2, 2); got (1, 3, 2)"),
        (dict(center=[[np.nan, 0.0]]), "center must be finite; got NaN or inf"),
        (dict(robot_pos=[[0.0, 0.0]], env_ids=[5]), "env_ids must lie in [0, 4); got values from 5 to 5"),
        (dict(robot_pos=[[0.0, 0.0]], env_ids=[1.0]), "env_ids must be a 1-D sequence of ints in [0, 4)"),
    ],
)
def test_bad_state_raises(kwargs, message):
    """set_state rejects wrong shapes, non-finite values and bad env ids with StateError."""
    env = GroupJoinEnv(EnvConfig(num_envs=4), device="cpu")
    kwargs.setdefault("env_ids", [0])
    with pytest.raises(StateError, match=re.escape(message)):
        env.set_state(**kwargs)


def test_bad_device_and_seed_raise():
    """Unknown devices, missing CUDA and bad seeds raise ConfigError."""
    with pytest.raises(ConfigError, match=re.escape("device must be 'cpu', 'cuda' or 'cuda:N'; got 'tpu'")):
        GroupJoinEnv(EnvConfig(num_envs=1), device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match=re.escape("asked for CUDA, but no CUDA device is available")):
            GroupJoinEnv(EnvConfig(num_envs=1), device="cuda")
    env = GroupJoinEnv(EnvConfig(num_envs=1), device="cpu")
    with pytest.raises(ConfigError, match=re.escape("seed must be a non-negative int; got -1")):
        env.reset(seed=-1)
