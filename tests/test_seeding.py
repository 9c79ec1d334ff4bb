"""Seeds: any non-negative int gymnasium takes reaches every entry point; streams of seeds below 2**31 are unchanged."""

import re

import gymnasium as gym
import numpy as np
import pytest
import torch

import gj_warp  # noqa: F401  (registers the env)
from gj_warp.config import EnvConfig
from gj_warp.env import GroupJoinEnv
from gj_warp.errors import ConfigError
from gj_warp.ppo.config import TrainConfig
from point_env import PointGoalEnv
from gj_warp.ppo.sync import LocalSync
from gj_warp.seeding import check_seed, fold_seed, kernel_seed

ID = "gj_warp/GroupJoin-v0"
LARGE = [2**31, 3_000_000_000, 2**32 - 1, 2**32 + 5, 2**64 + 1]


def spawn(env: GroupJoinEnv) -> np.ndarray:
    return np.concatenate([env.state.center.numpy(), env.state.robot_pos.numpy()], axis=1)


def test_a_small_seed_spawns_the_episodes_it_always_has():
    """seed 2**31 - 1, episodes 0 / 1 / 0 of envs 0-2: the centres and robot starts that aca6471's code spawned."""
    env = GroupJoinEnv(EnvConfig(num_envs=3), device="cpu")
    env.reset(seed=2**31 - 1)
    env.start_next_episodes(torch.tensor([False, True, False]))
    # Printed by aca6471 (before seeds above 2**31 were taken), same config and calls.
    expected = np.array([[-2.9887590408325195, -5.579594612121582, 1.7931852340698242, 3.1050682067871094],
                         [0.22627687454223633, 0.8363924026489258, 1.5848636627197266, -5.649499416351318],
                         [-3.115861415863037, 5.344038009643555, 2.2794923782348633, 1.3442306518554688]],
                        dtype=np.float32)
    np.testing.assert_array_equal(spawn(env), expected)
    assert env.state.seed.tolist() == [2**31 - 1] * 3


def test_fold_keeps_seeds_that_fit_and_hashes_the_rest_into_range():
    """Below 2**bits a seed is itself; above, a fixed value in range (pinned: the same on every machine)."""
    assert [fold_seed(s, 31) for s in (0, 5, 2**31 - 1)] == [0, 5, 2**31 - 1]
    assert fold_seed(2**32 - 1, 32) == 2**32 - 1 and fold_seed(2**64 - 1, 64) == 2**64 - 1
    assert [kernel_seed(s) for s in (2**31, 3_000_000_000, 2**32 + 5)] == [1126738265, 1985961941, 115803651]
    assert fold_seed(2**70, 32) == 809417577
    folded = [kernel_seed(s) for s in LARGE]
    assert all(0 <= s < 2**31 for s in folded) and len(set(folded)) == len(LARGE)


@pytest.mark.parametrize("seed", [2**31, 2**32 + 5, np.uint32(3_000_000_000), np.int64(2**33)])
def test_the_core_env_takes_large_seeds_as_a_function_of_seed_env_and_episode(seed):
    """A large seed (int or NumPy) gives env i's episode e the stream of its folded seed, whatever the batch size."""
    big = GroupJoinEnv(EnvConfig(num_envs=3), device="cpu")
    big.reset(seed=seed)
    assert big.seed == int(seed) and type(big.seed) is int
    assert big.state.seed.tolist() == [kernel_seed(int(seed))] * 3
    small = GroupJoinEnv(EnvConfig(num_envs=2), device="cpu")
    small.reset(seed=kernel_seed(int(seed)))  # the folded seed restarts the same streams
    np.testing.assert_array_equal(spawn(big)[:2], spawn(small))
    big.start_next_episodes(torch.tensor([True, False, False]))
    small.start_next_episodes(torch.tensor([True, False]))
    np.testing.assert_array_equal(spawn(big)[:2], spawn(small))
    other = GroupJoinEnv(EnvConfig(num_envs=1), device="cpu")
    other.reset(seed=int(seed) + 1)
    assert not np.array_equal(spawn(other)[0], spawn(small)[0])


@pytest.mark.parametrize("seed", [-1, True, 1.5, "3"])
def test_seeds_that_are_not_non_negative_ints_are_refused(seed):
    """A negative number, a bool, a float or a string is a ConfigError naming what is allowed."""
    with pytest.raises(ConfigError, match=re.escape(f"seed must be a non-negative int; got {seed!r}")):
        GroupJoinEnv(EnvConfig(num_envs=1), device="cpu").reset(seed=seed)
    with pytest.raises(ConfigError, match=re.escape(f"TrainConfig.seed must be a non-negative int; got {seed!r}")):
        TrainConfig(seed=seed)


def test_gym_envs_take_large_and_numpy_seeds():
    """gym.make and make_vec take seeds of 2**32 + 5, 3e9 as np.uint32, and lists of them, as the core env does."""
    single = gym.make(ID)
    obs, _ = single.reset(seed=2**32 + 5)
    again, _ = single.reset(seed=np.int64(2**32 + 5))
    np.testing.assert_array_equal(obs, again)
    assert single.unwrapped.env.seed == 2**32 + 5
    venv = gym.make_vec(ID, num_envs=2)
    batch, _ = venv.reset(seed=[np.uint32(3_000_000_000), 2**32 + 5])
    np.testing.assert_array_equal(batch[1], venv.reset(seed=2**32 + 5)[0][1])
    np.testing.assert_array_equal(batch[0], venv.reset(seed=3_000_000_000)[0][0])
    assert venv.np_random_seed == 3_000_000_000  # gymnasium's own generator was seeded too


def test_sb3_vecenv_seeds_reach_the_env():
    """SB3's DummyVecEnv.seed() with a uint32 seed near 2**32 (as it draws them) resets its envs, seed + index each."""
    vec_env_module = pytest.importorskip("stable_baselines3.common.vec_env")
    venv = vec_env_module.DummyVecEnv([lambda: gym.make(ID)] * 2)
    venv.seed(2**32 - 2)
    first = venv.reset()
    assert [e.unwrapped.env.seed for e in venv.envs] == [2**32 - 2, 2**32 - 1]
    venv.seed(2**32 - 2)
    np.testing.assert_array_equal(venv.reset(), first)


def test_train_config_and_rank_seeds_take_large_seeds():
    """TrainConfig keeps a large or NumPy seed as a Python int; ranks of seeds below 2**31 wrap as before, others not."""
    cfg = TrainConfig(seed=np.uint32(3_000_000_000), best_seed=2**40)
    assert cfg.seed == 3_000_000_000 and type(cfg.seed) is int and cfg.best_seed == 2**40
    sync = LocalSync()
    sync.rank = 2
    assert sync.rank_seed(2**31 - 1) == (2**31 - 1 + 2 * 100_003) % 2**31
    assert sync.rank_seed(2**31) == 2**31 + 2 * 100_003


def test_point_env_and_random_policy_take_seeds_above_64_bits():
    """The test env and the random policy fold seeds past torch's 64-bit generators and keep smaller ones."""
    from gj_warp.policies import RandomPolicy

    env = PointGoalEnv(2, episode_steps=5)
    a, _ = env.reset(seed=2**64 + 1)
    b, _ = env.reset(seed=fold_seed(2**64 + 1, 64))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert check_seed(np.uint32(7)) == 7
    policy = RandomPolicy(GroupJoinEnv(EnvConfig(num_envs=2), device="cpu"), seed=2**70)
    assert policy().shape == (2, 2)


def test_training_runs_with_a_seed_above_2_to_the_32(tmp_path):
    """train() with seed 2**32 + 5 seeds Python, NumPy, torch and the envs, and trains (NumPy alone takes < 2**32)."""
    from gj_warp.ppo.config import NetConfig, PPOConfig
    from gj_warp.ppo.trainer import train

    cfg = TrainConfig(env=EnvConfig(num_envs=4), ppo=PPOConfig(num_steps=4, num_minibatches=1, update_epochs=1),
                      net=NetConfig(hidden=(8,)), total_steps=16, seed=2**32 + 5, out=str(tmp_path / "run"),
                      progress=False, best_every=0)
    result = train(cfg, env=PointGoalEnv(4, episode_steps=10))
    assert result.global_step == 16
