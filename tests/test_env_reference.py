"""The Warp kernels against the NumPy reference of SPEC §2-6 on random scenes."""

import numpy as np
import pytest
import torch

import reference as ref
from conftest import random_scenes
from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.config import REWARD_TERMS

N_SCENES = 160


def env_state_np(env, i):
    s = env.state
    return {name: s[name][i].cpu().numpy().astype(np.float64) for name in
            ("robot_pos", "robot_vel", "robot_forward", "robot_force", "human_pos", "human_vel",
             "human_heading", "human_force", "human_repulsion", "center")} | {"step": float(s.step[i])}


@pytest.fixture(params=[2, 3])
def num_humans(request):
    return request.param


@pytest.fixture(params=[("world", "v0.2a"), ("robot", "polite")], ids=["thesis", "default"])
def task(request):
    """(obs_frame, reward_preset): the thesis' observation and reward, and the default task's."""
    return dict(obs_frame=request.param[0], reward_preset=request.param[1])


def test_derived_forces_match_reference(device, num_humans, task):
    """set_state recomputes F_robot, F_i, |F_rep,i|, headings, forward and obs exactly as the reference."""
    env = GroupJoinEnv(EnvConfig(num_envs=N_SCENES, num_humans=num_humans, **task), device=device)
    scenes = random_scenes(N_SCENES, num_humans, seed=1)
    obs = env.set_state(**scenes).cpu().numpy()
    for i in range(N_SCENES):
        got = env_state_np(env, i)
        st = {k: np.array(v[i], dtype=np.float64) for k, v in scenes.items()}
        st["robot_forward"] = got["robot_forward"].copy()
        st["human_heading"] = got["human_heading"].copy()
        ref.derived(st, 1.0)
        for name in ("robot_forward", "robot_force", "human_force", "human_repulsion", "human_heading"):
            np.testing.assert_allclose(got[name], st[name], rtol=1e-4, atol=1e-4, err_msg=f"{name} env {i}")
        np.testing.assert_allclose(obs[i], ref.vector_obs(st, 24.5, task["obs_frame"]), rtol=1e-5, atol=1e-5)


def test_one_step_matches_reference(device, num_humans, task):
    """A full step (robot, humans, contacts, derived state, reward terms, flags, obs) matches the reference."""
    cfg = EnvConfig(num_envs=N_SCENES, num_humans=num_humans, episode_steps=3, **task)
    env = GroupJoinEnv(cfg, device=device)
    scenes = random_scenes(N_SCENES, num_humans, seed=2)
    env.set_state(**scenes)
    env.state.step[:] = torch.arange(N_SCENES, device=env.device, dtype=torch.int32) % 3  # some truncate
    before = [env_state_np(env, i) for i in range(N_SCENES)]
    actions = torch.empty(N_SCENES, 2).uniform_(-1.5, 1.5, generator=torch.Generator().manual_seed(3))
    obs, reward, terminated, truncated, info = env.step(actions.to(env.device))
    obs, reward = obs.cpu().numpy(), reward.cpu().numpy()
    terms = {k: v.cpu().numpy() for k, v in info["reward_terms"].items()}
    final_obs = info["final_obs"].cpu().numpy()
    reached = {"intrusion": 0, "overlap": 0, "wall": 0, "settled": 0, "success": 0, "truncated": 0, "speed_cap": 0}
    for i in range(N_SCENES):
        st, want_terms, term, trunc, want_obs = ref.step(before[i], actions[i].numpy(), cfg)
        assert bool(terminated[i]) == term and bool(truncated[i]) == trunc, f"flags env {i}"
        for name in REWARD_TERMS:
            np.testing.assert_allclose(terms[name][i], want_terms[name], rtol=1e-4, atol=2e-6, err_msg=f"{name} env {i}")
        np.testing.assert_allclose(reward[i], sum(want_terms.values()), rtol=1e-4, atol=1e-5)
        if term or trunc:
            np.testing.assert_allclose(final_obs[i], want_obs, rtol=1e-4, atol=1e-5)
            fs = {k: v[i].cpu().numpy() for k, v in info["final_state"].items()}
            for name in ("robot_pos", "robot_vel", "human_pos", "human_vel"):
                np.testing.assert_allclose(fs[name], st[name], rtol=1e-4, atol=1e-5, err_msg=f"final {name} env {i}")
            assert info["episode_length"][i] == before[i]["step"] + 1
        else:
            got = env_state_np(env, i)
            for name in ("robot_pos", "robot_vel", "human_pos", "human_vel", "robot_force", "human_force", "human_repulsion"):
                np.testing.assert_allclose(got[name], st[name], rtol=1e-4, atol=1e-4, err_msg=f"{name} env {i}")
            np.testing.assert_allclose(obs[i], want_obs, rtol=1e-4, atol=1e-5)
        pos = ref.agents(before[i]["robot_pos"], before[i]["human_pos"])
        reached["intrusion"] += st["human_repulsion"].max() > 0
        reached["overlap"] += any(np.linalg.norm(pos[a] - pos[b]) < 0.56 for a in range(len(pos)) for b in range(a))
        reached["wall"] += np.abs(ref.agents(st["robot_pos"], st["human_pos"])).max() >= 24.5 - 0.281
        reached["settled"] += any(abs(np.linalg.norm(h - before[i]["center"]) - 1) < 0.1 for h in before[i]["human_pos"])
        reached["success"] += term
        reached["truncated"] += trunc
        reached["speed_cap"] += np.linalg.norm(before[i]["robot_vel"]) > 5
    assert all(v > 0 for v in reached.values()), reached


def wall_pair_scenes(n: int, k: int, seed: int) -> dict:
    """Two-member groups centred 23.5 m out on a random wall, far from the origin, each member the other's
    only social neighbour (the rest of the humans 6+ m inward); the robot far inward, or beyond one member
    so that this member is its only social neighbour."""
    rng = np.random.default_rng(seed)
    along = rng.uniform(-23.5, 23.5, n)
    wall = rng.choice([-23.5, 23.5], n)
    on_x = rng.random(n) < 0.5
    mid = np.where(on_x[:, None], np.stack([wall, along], -1), np.stack([along, wall], -1))
    inward = np.where(on_x[:, None], np.stack([-np.sign(wall), 0 * wall], -1), np.stack([0 * wall, -np.sign(wall)], -1))
    ang = rng.uniform(0, 2 * np.pi, n)
    axis = np.stack([np.cos(ang), np.sin(ang)], -1)
    sep = rng.uniform(0.8, 4.8, n)
    human = mid[:, None] + inward[:, None] * (6.0 + 1.5 * np.arange(k))[None, :, None]
    human[:, 0] = mid - 0.5 * sep[:, None] * axis
    human[:, 1] = mid + 0.5 * sep[:, None] * axis
    beyond = rng.uniform(np.maximum(0.6, 5.2 - sep), 4.8)
    robot = np.where((np.arange(n) % 2 == 0)[:, None], mid + 12.0 * inward, human[:, 0] - beyond[:, None] * axis)
    limit = 24.5 - 0.281  # inside the walls
    return dict(robot_pos=np.clip(robot, -limit, limit), robot_vel=rng.uniform(-1, 1, (n, 2)),
                human_pos=np.clip(human, -limit, limit), human_vel=rng.uniform(-1, 1, (n, k, 2)),
                center=mid + rng.uniform(-0.5, 0.5, (n, 2)))


def test_forces_near_walls_match_reference(device, num_humans):
    """Far from the origin, a lone social neighbour's equality force is exactly 0 on humans and robot alike."""
    env = GroupJoinEnv(EnvConfig(num_envs=N_SCENES, num_humans=num_humans), device=device)
    env.set_state(**wall_pair_scenes(N_SCENES, num_humans, seed=4))
    lone = {"human": 0, "robot": 0}
    for i in range(N_SCENES):
        got = env_state_np(env, i)
        st = got | {"robot_forward": got["robot_forward"].copy(), "human_heading": got["human_heading"].copy()}
        ref.derived(st, 1.0)  # in float64 from the very float32 positions the kernels saw
        for name in ("robot_force", "human_force"):
            np.testing.assert_allclose(got[name], st[name], rtol=1e-4, atol=1e-4, err_msg=f"{name} env {i}")
        pos = ref.agents(got["robot_pos"], got["human_pos"])
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        lone_neighbour = ((dist < ref.SOCIAL).sum(1) == 2) & (np.abs(pos).max(1) > 23.0)
        unsettled = np.abs(np.linalg.norm(pos - got["center"], axis=1) - 1.0) >= ref.SETTLED_BAND
        lone["robot"] += lone_neighbour[0] and unsettled[0]
        lone["human"] += int((lone_neighbour & unsettled)[1:].sum())
    assert lone["robot"] >= 15 and lone["human"] >= 100, lone
