"""torchrl's GymEnv and GymWrapper on the registered env (skipped where torchrl is not installed)."""

import re

import gymnasium as gym
import pytest
from gymnasium.vector import AutoresetMode

import gj_warp  # noqa: F401  (registers the env id)

torchrl_envs = pytest.importorskip("torchrl.envs")
ID = "gj_warp/GroupJoin-v0"


def test_gym_env_builds_and_rolls_out():
    """GymEnv(ID) builds the single env (its frameskip probe gets the TypeError it expects) and rolls out 5 steps."""
    rollout = torchrl_envs.GymEnv(ID, episode_steps=3).rollout(5, break_when_any_done=False)
    assert tuple(rollout.batch_size) == (5,)
    assert rollout["next", "truncated"].squeeze(-1).tolist() == [False, False, True, False, False]


def test_gym_wrapper_runs_make_vec_without_auto_reset():
    """GymWrapper(make_vec(..., autoreset_mode=DISABLED)), torchrl's preferred mode, rolls out past an episode end."""
    venv = gym.make_vec(ID, num_envs=2, autoreset_mode=AutoresetMode.DISABLED, episode_steps=3)
    rollout = torchrl_envs.GymWrapper(venv).rollout(8, break_when_any_done=False)
    assert tuple(rollout.batch_size) == (2, 8)


def test_gym_wrapper_refuses_next_step_naming_the_modes_that_work():
    """torchrl refuses NEXT_STEP itself, naming SAME_STEP and DISABLED."""
    venv = gym.make_vec(ID, num_envs=2)
    with pytest.raises(RuntimeError, match=re.escape("must be one of SAME_STEP or DISABLED")):
        torchrl_envs.GymWrapper(venv)


@pytest.mark.xfail(strict=True, reason="issue 57: torchrl's terminal-observation reader cannot read the native "
                                        "SAME_STEP info (stacked final_obs, nested final_info); use DISABLED")
def test_gym_wrapper_runs_make_vec_in_same_step_mode():
    """GymWrapper(make_vec(..., autoreset_mode=SAME_STEP)) rolls out past an episode end (known to fail: see reason)."""
    venv = gym.make_vec(ID, num_envs=2, autoreset_mode=AutoresetMode.SAME_STEP, episode_steps=3)
    torchrl_envs.GymWrapper(venv).rollout(8, break_when_any_done=False)
