"""Third-party code on the gymnasium faces: gymnasium's vector wrappers, SB3, a CleanRL-shaped loop, the docs' snippets."""

import re
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import TimeAwareObservation
from gymnasium.wrappers import vector as vw

import gj_warp  # noqa: F401  (registers the env id)

ID = "gj_warp/GroupJoin-v0"
README = Path(__file__).resolve().parents[1] / "docs" / "environment.md"  # the snippets left the README with issue 58
SECTION = "## Using gj_warp with gymnasium, SB3 and CleanRL"


def readme_snippets() -> list[str]:
    """The python blocks of docs/environment.md's gymnasium/SB3/CleanRL section, in order."""
    text = README.read_text()
    section = text[text.index(SECTION):]
    section = section[:section.index("\n## ", len(SECTION))]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def _step_all(envs, steps: int, mode: AutoresetMode):
    """Random steps; under DISABLED the ended envs are reset by mask, as that mode asks of the caller."""
    for _ in range(steps):
        _, _, terminated, truncated, info = envs.step(envs.action_space.sample())
        done = np.logical_or(terminated, truncated)
        if mode == AutoresetMode.DISABLED and done.any():
            envs.reset(options={"reset_mask": done})
    return info


@pytest.mark.filterwarnings("ignore:.*autoreset mode is same-step")  # RecordVideo's note on SAME_STEP, expected
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_gymnasium_vector_wrappers_run_on_make_vec(mode, tmp_path):
    """RecordEpisodeStatistics, ClipAction, RescaleAction, NormalizeReward, NormalizeObservation (NEXT_STEP: gymnasium
    refuses the others), RecordVideo and DictInfoToList wrap make_vec in each mode and count every episode."""
    base = gym.make_vec(ID, num_envs=3, episode_steps=6, autoreset_mode=mode, render_mode="rgb_array",
                        camera_width=16, camera_height=16)
    envs = stats = vw.RecordEpisodeStatistics(base)
    two = np.full(2, 2.0, np.float32)
    envs = vw.ClipAction(vw.RescaleAction(envs, min_action=-two, max_action=two))
    envs = vw.NormalizeReward(envs)
    if mode == AutoresetMode.NEXT_STEP:
        envs = vw.NormalizeObservation(envs)
    else:  # NormalizeObservation refuses the other modes itself: gymnasium 1.4 with a ValueError, 1.2-1.3 by assert
        with pytest.raises((ValueError, AssertionError)) as refused:
            vw.NormalizeObservation(envs)
        assert isinstance(refused.value, AssertionError) or "autoreset_mode" in str(refused.value)
    envs = vw.RecordVideo(envs, str(tmp_path / "videos"), episode_trigger=lambda episode: episode == 0,
                          disable_logger=True)
    obs, info = envs.reset(seed=0)
    assert obs.shape == (3, 16) and info == {}
    _step_all(envs, 14, mode)
    envs.close()
    assert len(stats.return_queue) == 6
    # gymnasium's RecordEpisodeStatistics counts SAME_STEP lengths only from 1.4 on (before, as if NEXT_STEP)
    if mode != AutoresetMode.SAME_STEP or tuple(map(int, gym.__version__.split(".")[:2])) >= (1, 4):
        assert set(stats.length_queue) == {6}
    assert list((tmp_path / "videos").glob("*.mp4"))
    listed = vw.DictInfoToList(gym.make_vec(ID, num_envs=2, episode_steps=2, autoreset_mode=mode))
    listed.reset(seed=0)
    infos = _step_all(listed, 2, AutoresetMode.NEXT_STEP)
    assert len(infos) == 2 and infos[1]["episode_length"] == 2 and "success" in infos[0]["reward_terms"]


def test_record_episode_statistics_agrees_with_the_env():
    """RecordEpisodeStatistics' returns are the env's episode_return (the NEXT_STEP reset step counts for neither)."""
    envs = vw.RecordEpisodeStatistics(gym.make_vec(ID, num_envs=2, episode_steps=4))
    envs.reset(seed=3)
    own = []
    for _ in range(9):
        _, _, terminated, truncated, info = envs.step(envs.action_space.sample())
        if "episode" in info:
            np.testing.assert_allclose(info["episode"]["r"][info["_episode"]], info["episode_return"][info["_episode"]], rtol=1e-5)
            own.extend(info["episode_return"][info["_episode"]])
    np.testing.assert_allclose(list(envs.return_queue), own, rtol=1e-5)
    assert len(own) == 4


def test_time_aware_observation_reads_the_episode_limit():
    """TimeAwareObservation wraps gym.make's env (spec.max_episode_steps is the env's limit)."""
    env = TimeAwareObservation(gym.make(ID, episode_steps=50))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (17,) and env.observation_space.shape == (17,)


@pytest.mark.parametrize("obs_mode", ["vector", "camera", "camera_speed"])
def test_sb3_check_env_passes_without_warnings(obs_mode):
    """SB3's env checker accepts the single env without a warning."""
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID, obs_mode=obs_mode, camera_width=40, camera_height=40))  # CnnPolicy's 36x36 minimum


def test_readme_gymnasium_snippet_runs(tmp_path, monkeypatch):
    """docs/environment.md's gymnasium snippet runs as written and records a video of the first episode."""
    monkeypatch.chdir(tmp_path)
    exec(readme_snippets()[0], {})
    assert (tmp_path / "videos" / "rl-video-episode-0.mp4").stat().st_size > 0


def test_readme_sb3_snippet_learns_on_the_single_env_and_a_vec_env(tmp_path, monkeypatch):
    """docs/environment.md's SB3 snippet runs PPO.learn on the env and on a DummyVecEnv of it; success_rate is fed."""
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))  # SB3's logger folder, /tmp/SB3-<date> otherwise
    namespace = {}
    exec(readme_snippets()[1], namespace)
    model = namespace["model"]
    assert model.num_timesteps >= 1024 and len(model.ep_success_buffer) >= 2


def test_readme_cleanrl_snippet_sees_every_episode(capsys):
    """docs/environment.md's CleanRL-shaped loop runs on make_vec unchanged and reports at least two ended episodes per env
    (two truncations of 200 steps in 600, more where the linear policy happens to join)."""
    exec(readme_snippets()[2], {})
    lines = capsys.readouterr().out.splitlines()
    assert len([line for line in lines if "episodic_return=" in line]) >= 32


def test_cleanrl_loop_bootstraps_from_final_obs_under_same_step():
    """The older CleanRL layout (SAME_STEP): final_info/_final_info and final_obs of truncated episodes."""
    envs = gym.make_vec(ID, num_envs=4, episode_steps=5, autoreset_mode=AutoresetMode.SAME_STEP)
    next_obs, _ = envs.reset(seed=2)
    ended = 0
    for _ in range(10):
        next_obs, reward, terminations, truncations, infos = envs.step(envs.action_space.sample())
        real_next_obs = next_obs.copy()
        if "final_info" in infos:
            for i in np.flatnonzero(infos["_final_info"]):
                ended += 1
                assert infos["final_info"]["episode_length"][i] == 5
                if truncations[i]:
                    real_next_obs[i] = infos["final_obs"][i]
                    assert not np.array_equal(real_next_obs[i], next_obs[i])
    assert ended == 8
