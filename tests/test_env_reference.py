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
