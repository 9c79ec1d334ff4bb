"""gj_warp.sb3.GroupJoinSB3VecEnv: SB3's VecEnv contract against DummyVecEnv and the batched env, and SB3 on it."""

import re

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor  # noqa: E402

import gj_warp  # noqa: F401, E402  (registers the env id)
from gj_warp import ConfigError  # noqa: E402
from gj_warp.sb3 import GroupJoinSB3VecEnv  # noqa: E402

ID = "gj_warp/GroupJoin-v0"
# Robot 0.997 m from the centre, moving at it: one zero-action step brings it inside the o-space (joined), as in
# tests/test_env.py's auto-reset test.
JOIN = dict(robot_pos=[[0.0, -1.003]], center=[[0.0, 0.0]], human_pos=[[[1.0, 0.0], [-1.0, 0.0]]], robot_vel=[[0.0, 1.0]])
SB3_KEYS = ("TimeLimit.truncated", "is_success")


def _actions(steps: int, n: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-1, 1, (steps, n, 2)).astype(np.float32)


def test_matches_dummy_vec_env_over_the_single_env():
    """N = 1 and seed 7: observations, rewards, dones, TimeLimit.truncated, is_success and terminal_observation
    equal DummyVecEnv's over gym.make's env for three 5-step episodes and one that joins on its first step."""
    ours = GroupJoinSB3VecEnv(num_envs=1, episode_steps=5)
    ref = DummyVecEnv([lambda: gym.make(ID, episode_steps=5)])
    assert ours.seed(7) == ref.seed(7) == [7]
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    actions = _actions(16, 1)
    done_steps = []
    for t in range(16):
        if t == 15:  # both envs placed one step from joining: the last episode terminates with success
            ours.venv.env.set_state(**JOIN, env_ids=[0])
            ref.envs[0].unwrapped.env.set_state(**JOIN, env_ids=[0])
            actions[t] = 0.0
        obs, reward, done, info = ours.step(actions[t])
        ref_obs, ref_reward, ref_done, ref_info = ref.step(actions[t])
        np.testing.assert_array_equal(obs, ref_obs)
        np.testing.assert_array_equal(reward, ref_reward)
        np.testing.assert_array_equal(done, ref_done)
        assert reward.dtype == np.float32 and done.dtype == np.bool_
        assert {k: info[0][k] for k in SB3_KEYS if k in info[0]} == {k: ref_info[0][k] for k in SB3_KEYS if k in ref_info[0]}
        assert ("terminal_observation" in info[0]) == bool(done[0]) == ("terminal_observation" in ref_info[0])
        if done[0]:
            done_steps.append(t)
            np.testing.assert_array_equal(info[0]["terminal_observation"], ref_info[0]["terminal_observation"])
            assert not np.array_equal(obs[0], info[0]["terminal_observation"])  # the returned obs is the reset one
    # By hand: 5-step episodes end on steps 4, 9, 14 (truncated, not joined); step 15 joins.
    assert done_steps == [4, 9, 14, 15]
    assert info[0]["is_success"] is True and info[0]["TimeLimit.truncated"] is False


def test_batch_matches_the_batched_env_reset_by_hand():
    """N = 3 after seed(5): each step equals make_vec's DISABLED env (seeds 5, 6, 7) reset by mask after its ends;
    terminal_observation is that env's last observation; env 2's joining step says is_success."""
    ours = GroupJoinSB3VecEnv(num_envs=3, episode_steps=4)
    ref = gym.make_vec(ID, num_envs=3, episode_steps=4, autoreset_mode="DISABLED")
    ours.seed(5)
    np.testing.assert_array_equal(ours.reset(), ref.reset(seed=[5, 6, 7])[0])
    actions = _actions(10, 3)
    ends = []
    for t in range(10):
        if t == 6:
            ours.venv.env.set_state(**JOIN, env_ids=[2])
            ref.env.set_state(**JOIN, env_ids=[2])
            actions[t, 2] = 0.0
        obs, reward, done, infos = ours.step(actions[t])
        last, ref_reward, terminated, truncated, _ = ref.step(actions[t])
        ended = terminated | truncated
        np.testing.assert_array_equal(done, ended)
        np.testing.assert_array_equal(reward, ref_reward)
        np.testing.assert_array_equal([info["TimeLimit.truncated"] for info in infos], truncated & ~terminated)
        for i in np.flatnonzero(ended):
            ends.append((t, int(i), infos[i]["is_success"]))
            np.testing.assert_array_equal(infos[i]["terminal_observation"], last[i])
            assert infos[i]["is_success"] is bool(terminated[i])
        assert all(("terminal_observation" in info) == d for info, d in zip(infos, done))
        if ended.any():
            last = ref.reset(options={"reset_mask": ended})[0]
        np.testing.assert_array_equal(obs, last)
    # By hand: 4-step episodes end on steps 3 and 7 unjoined; env 2, placed at step 6, joins on that step.
    assert ends == [(3, 0, False), (3, 1, False), (3, 2, False), (6, 2, True), (7, 0, False), (7, 1, False)]


def test_ppo_learns_and_evaluate_policy_runs_on_it():
    """PPO("MlpPolicy").learn and evaluate_policy run on the VecEnv in VecMonitor and fill SB3's episode buffers."""
    vec = VecMonitor(GroupJoinSB3VecEnv(num_envs=8, episode_steps=16))
    model = PPO("MlpPolicy", vec, n_steps=32, batch_size=64, n_epochs=1, seed=3, device="cpu")
    model.learn(512)
    assert model.num_timesteps == 512 and len(model.ep_info_buffer) == 8 * 2 * 2
    assert len(model.ep_success_buffer) == len(model.ep_info_buffer)
    mean, std = evaluate_policy(model, vec, n_eval_episodes=8, warn=False)
    assert np.isfinite(mean) and np.isfinite(std)
    vec.close()


def test_attributes_and_methods_act_on_the_batch():
    """get_attr gives the batch's value per env; set_attr and env_method take every env or a ConfigError."""
    vec = GroupJoinSB3VecEnv(num_envs=3, render_mode="rgb_array_topdown")
    assert vec.render_mode == "rgb_array_topdown" and vec.get_attr("render_mode", [0, 2]) == ["rgb_array_topdown"] * 2
    assert vec.has_attr("num_envs") and not vec.has_attr("no_such_attribute")
    vec.set_attr("label", "batch")
    assert vec.get_attr("label") == ["batch"] * 3
    message = ("set_attr: the 3 envs of GroupJoinSB3VecEnv are one batched env, so it acts on all of them at once; "
               "indices must be None or every index; got [1]")
    with pytest.raises(ConfigError, match=re.escape(message)):
        vec.set_attr("label", "one", indices=1)
    with pytest.raises(ConfigError, match=re.escape("indices must be ints in [0, 3); got [3]")):
        vec.get_attr("label", [3])
    frames = vec.env_method("render")
    assert len(frames) == 3 and frames[0][2].shape == (256, 256, 3)
    assert [f.shape for f in vec.get_images()] == [(256, 256, 3)] * 3
    assert vec.env_is_wrapped(Monitor) == [False] * 3


def test_camera_observations_are_dicts_and_multi_input_ppo_learns_on_them():
    """In a camera mode the observations and terminal_observation are dicts of arrays (one per env in the info),
    and PPO("MultiInputPolicy") learns on them (40x40: NatureCNN's smallest input is 36x36)."""
    vec = GroupJoinSB3VecEnv(num_envs=2, episode_steps=2, obs_mode="camera_speed", camera_width=40, camera_height=40)
    obs = vec.reset()
    assert set(obs) == set(vec.observation_space.spaces) == {"image", "speed"}
    for _ in range(2):
        obs, _, done, infos = vec.step(np.zeros((2, 2), np.float32))
    assert done.all()
    terminal = infos[1]["terminal_observation"]
    assert {k: v.shape for k, v in terminal.items()} == {k: s.shape for k, s in vec.observation_space.spaces.items()}
    model = PPO("MultiInputPolicy", vec, n_steps=4, batch_size=8, n_epochs=1, seed=0, device="cpu")
    model.learn(8)
    assert model.num_timesteps == 8


def test_keywords_the_contract_fixes_are_refused():
    """autoreset_mode, array, copy and episode_statistics are SB3's to fix: a ConfigError names them."""
    message = "GroupJoinSB3VecEnv: array, autoreset_mode cannot be chosen"
    with pytest.raises(ConfigError, match=re.escape(message)):
        GroupJoinSB3VecEnv(num_envs=2, autoreset_mode="NEXT_STEP", array="torch")


def test_benchmark_rows_name_each_path_and_dummy_vec_env_only_up_to_its_limit():
    """scripts/bench.py sb3: a row per path and N, DummyVecEnv only where N <= dummy_max_envs, rates positive."""
    from gj_warp.benchmarks import sb3

    rows = sb3.run(sb3.Config(num_envs=[1, 4], dummy_max_envs=1, steps_per_call=2, min_seconds=0.0,
                              rollout_samples=8, iterations=1))
    assert [(r["N"], r["path"], r["n_steps"]) for r in rows] == [
        (1, "GroupJoinSB3VecEnv", 8), (1, "DummyVecEnv of gym.make", 8), (4, "GroupJoinSB3VecEnv", 2)]
    assert all(r["random actions env-steps/s"] > 0 and r["PPO.learn env-steps/s"] > 0 for r in rows)
