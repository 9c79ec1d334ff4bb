"""The truncation plan: the trainer bootstraps V(final_obs) only for the envs that can reach the episode limit at a
step, and that gives the same training as bootstrapping every env on every step."""

import json
import re

import pytest
import torch

from gj_warp.config import EnvConfig
from gj_warp.env import GroupJoinEnv
from gj_warp.errors import TrainingError
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.run_log import without_timing
from gj_warp.ppo.trainer import train
from gj_warp.ppo.truncation import TruncationPlan, select_envs
from point_env import PointGoalEnv


class UnplannedEnv(PointGoalEnv):
    """PointGoalEnv that does not report its step counters: the trainer bootstraps every env on every step."""

    steps_to_truncation = None


class MisreportingEnv(PointGoalEnv):
    """PointGoalEnv whose steps_to_truncation() is off by five steps."""

    def steps_to_truncation(self):
        return self.episode_steps + 5 - self.step_count


def config(tmp_path, name, lstm=0, iterations=6):
    return TrainConfig(env=EnvConfig(num_envs=16),
                       ppo=PPOConfig(num_steps=8, num_minibatches=2, update_epochs=2, learning_rate=3e-3, seq_len=8),
                       net=NetConfig(hidden=(32, 32), lstm_size=lstm), total_steps=16 * 8 * iterations,
                       out=str(tmp_path / name), progress=False, checkpoint_every=1000, best_every=0)


def rows(run_dir):
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return without_timing([json.loads(x) for x in lines])


def test_plan_lists_each_env_at_the_step_its_episode_reaches_the_limit():
    """Counters [0, 35, 49, 40] of 50-step episodes: env 2 at rollout step 0, env 3 at 9, env 1 at 14, env 0 not in 16."""
    env = PointGoalEnv(4, episode_steps=50)
    env.step_count = torch.tensor([0, 35, 49, 40], dtype=torch.int32)
    plan = TruncationPlan(env, num_steps=16, device=torch.device("cpu"))
    plan.plan()
    listed = {step: ids.tolist() for step, ids in enumerate(plan.ids) if len(ids)}
    assert plan.enabled and listed == {0: [2], 9: [3], 14: [1]}


def test_plan_is_off_for_episodes_no_longer_than_the_rollout():
    """With 8-step episodes and 16-step rollouts a restarted episode can end inside the rollout: every env, every step."""
    plan = TruncationPlan(PointGoalEnv(4, episode_steps=8), num_steps=16, device=torch.device("cpu"))
    plan.plan()
    assert not plan.enabled and plan.ids == [None] * 16


def test_select_envs_takes_rows_of_tensors_dicts_and_lstm_states():
    """select_envs picks the same rows of a tensor, of each entry of an obs dict and of both LSTM tensors."""
    x = torch.arange(12.0).reshape(4, 3)
    ids = torch.tensor([3, 1])
    assert select_envs(x, ids).tolist() == [[9.0, 10.0, 11.0], [3.0, 4.0, 5.0]]
    assert select_envs({"image": x, "speed": x[:, :2]}, ids)["speed"].tolist() == [[9.0, 10.0], [3.0, 4.0]]
    h, c = select_envs((x, -x), ids)
    assert h[0, 0].item() == 9.0 and c[1, 0].item() == -3.0
    assert select_envs(None, ids) is None


@pytest.mark.parametrize("lstm,goal_radius", [(0, 0.0), (8, 0.0), (0, 0.3)])
def test_planned_bootstrap_trains_as_bootstrapping_every_env(tmp_path, lstm, goal_radius):
    """20-step episodes and 8-step rollouts (with goal_radius 0.3 some episodes end early and restart their counters):
    the planned run's metrics and weights equal those of the run that bootstraps every env on every step."""
    planned = train(config(tmp_path, "planned", lstm), env=PointGoalEnv(16, episode_steps=20, goal_radius=goal_radius))
    every = train(config(tmp_path, "every", lstm), env=UnplannedEnv(16, episode_steps=20, goal_radius=goal_radius))
    a, b = rows(planned.run_dir), rows(every.run_dir)
    assert sum(r["episodes"] for r in a) >= 32  # at least two rounds of endings
    if goal_radius:
        assert 0 < sum(r["success_rate"] * r["episodes"] for r in a) < sum(r["episodes"] for r in a)
    assert len(a) == len(b)
    for row_a, row_b in zip(a, b):
        assert row_a.keys() == row_b.keys()
        for key in row_a:
            if row_b[key] is None:  # a metric with nothing to average this iteration is None in both runs
                assert row_a[key] is None, key
            else:
                assert row_a[key] == pytest.approx(row_b[key], rel=1e-4, abs=1e-6), key
    wa, wb = load_checkpoint(planned.run_dir)["agent"], load_checkpoint(every.run_dir)["agent"]
    for name in wa:
        torch.testing.assert_close(wa[name], wb[name], rtol=1e-4, atol=1e-6)


def test_a_truncation_the_plan_missed_stops_training(tmp_path):
    """An env whose steps_to_truncation() is wrong ends training with a TrainingError, not a silently cut-off value."""
    message = re.escape("were truncated at a step the env's steps_to_truncation() did not foresee")
    with pytest.raises(TrainingError, match=message):
        train(config(tmp_path, "bad"), env=MisreportingEnv(16, episode_steps=20, goal_radius=0.0))


def test_group_join_env_reports_the_steps_left_to_its_limit():
    """After 3 steps from reset every env of a 10-step GroupJoinEnv has 7 steps left, and a step later 6."""
    env = GroupJoinEnv(EnvConfig(num_envs=2, episode_steps=10))
    env.reset(seed=0)
    for _ in range(3):
        env.step(torch.zeros(2, 2))
    assert env.steps_to_truncation().tolist() == [7, 7]
    env.step(torch.zeros(2, 2))
    assert env.steps_to_truncation().tolist() == [6, 6]
    env.close()
