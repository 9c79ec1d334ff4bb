"""best.pt: the deterministic evaluation it is chosen by (hand-worked numbers), the tracker's order, and the
trainer keeping the best checkpoint (against a run stopped there, across a resume, without changing training)."""

import json
from pathlib import Path

import pytest
import torch

from gj_warp.config import EnvConfig
from gj_warp.errors import ConfigError
from gj_warp.ppo.best import BEST_NAME, BestTracker, greedy_score
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.run_log import without_timing
from gj_warp.ppo.trainer import train
from point_env import PointGoalEnv


class ConstantPolicy:
    """The same action in every env; counts the episode endings it is told of."""

    def __init__(self, action, num_envs):
        self.action, self.endings = torch.tensor(action).expand(num_envs, 2), 0

    def __call__(self, obs):
        return self.action

    def episode_ended(self, done):
        self.endings += int(done.sum())


def test_greedy_score_of_a_standing_policy_is_the_step_cost_of_whole_episodes():
    """Standing still where no goal can be reached: success 0, return −0.01 × 12 steps, every env's first episode."""
    env = PointGoalEnv(8, episode_steps=12, goal_radius=0.0)
    policy = ConstantPolicy([0.0, 0.0], 8)
    success, mean_return = greedy_score(env, policy, seed=3, max_steps=12)
    assert success == 0.0 and mean_return == pytest.approx(-0.12, abs=1e-6) and policy.endings == 8


def test_greedy_score_counts_first_episodes_only():
    """With the goal everywhere (radius 10) every env succeeds on its first step: success 1, return +1 − 0.01 + progress."""
    env = PointGoalEnv(4, episode_steps=12, goal_radius=10.0)
    success, mean_return = greedy_score(env, ConstantPolicy([0.0, 0.0], 4), seed=0, max_steps=12)
    assert success == 1.0 and mean_return == pytest.approx(0.99, abs=1e-6)  # no progress when standing


def test_tracker_prefers_success_then_return():
    """(0.5, 1) is kept, (0.25, 9) is not, (0.5, 2) is; the tracker remembers where the best was taken."""
    best = BestTracker()
    assert [best.update(i, 10 * i, *score) for i, score in enumerate([(0.5, 1.0), (0.25, 9.0), (0.5, 2.0)], 1)] == \
           [True, False, True]
    assert best.state_dict() == {"iteration": 3, "global_step": 30, "success_rate": 0.5, "return_mean": 2.0}


class ShrinkingGoalEnv(PointGoalEnv):
    """An evaluation env whose goal vanishes after its first 12 steps: evaluations after the first can only
    score worse, so the best checkpoint is the first one evaluated."""

    def step(self, actions):
        self.goal_radius = 0.5 if self.total_steps < 12 else 0.0
        return super().step(actions)


def config(tmp_path, name, iterations=6, **top):
    return TrainConfig(env=EnvConfig(num_envs=16), ppo=PPOConfig(num_steps=16, num_minibatches=4, update_epochs=2,
                                                                 learning_rate=3e-3),
                       net=NetConfig(hidden=(32, 32)), total_steps=16 * 16 * iterations, out=str(tmp_path / name),
                       progress=False, checkpoint_every=1000, best_every=2, **top)


def rows_of(path):
    return [json.loads(x) for x in (path / "metrics.jsonl").read_text().splitlines()]


def test_trainer_keeps_the_best_evaluated_checkpoint(tmp_path):
    """Evaluated at iterations 2, 4, 6 with the first scoring best: best.pt holds the weights of iteration 2."""
    train(config(tmp_path, "whole"), env=PointGoalEnv(16, episode_steps=12),
          best_env=ShrinkingGoalEnv(8, episode_steps=12))
    rows = rows_of(tmp_path / "whole")
    assert [r["iteration"] for r in rows if "greedy_success_rate" in r] == [2, 4, 6]
    saved = load_checkpoint(tmp_path / "whole" / BEST_NAME)
    assert saved["iteration"] == saved["best"]["iteration"] == 2
    assert saved["best"]["success_rate"] == rows[1]["greedy_success_rate"] > rows[3]["greedy_success_rate"] == 0.0
    stopped = config(tmp_path, "stopped").replace(stop_after_iterations=2, best_every=0)
    train(stopped, env=PointGoalEnv(16, episode_steps=12))
    there = load_checkpoint(tmp_path / "stopped")
    for name, tensor in saved["agent"].items():
        assert torch.equal(tensor, there["agent"][name]), name
    final = load_checkpoint(tmp_path / "whole")
    assert not all(torch.equal(t, final["agent"][n]) for n, t in saved["agent"].items())


def test_best_evaluations_leave_training_unchanged(tmp_path):
    """With and without best.pt the metrics (less timings and the evaluation's columns) and final weights agree."""
    train(config(tmp_path, "with"), env=PointGoalEnv(16, episode_steps=12), best_env=PointGoalEnv(8, episode_steps=12))
    train(config(tmp_path, "without").replace(best_every=0), env=PointGoalEnv(16, episode_steps=12))
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith("greedy")} for r in without_timing(rows)]
    assert strip(rows_of(tmp_path / "with")) == strip(rows_of(tmp_path / "without"))
    assert not (tmp_path / "without" / BEST_NAME).exists() and (tmp_path / "with" / BEST_NAME).exists()
    a, b = load_checkpoint(tmp_path / "with"), load_checkpoint(tmp_path / "without")
    for name, tensor in a["agent"].items():
        assert torch.equal(tensor, b["agent"][name]), name


def test_resumed_run_keeps_the_same_best_checkpoint(tmp_path):
    """Stopped after 3 of 6 iterations and resumed, the run ends with the best.pt of an uninterrupted run."""
    train(config(tmp_path, "whole"), env=PointGoalEnv(16, episode_steps=12), best_env=PointGoalEnv(8, episode_steps=12))
    part = config(tmp_path, "part")
    train(part.replace(stop_after_iterations=3), env=PointGoalEnv(16, episode_steps=12),
          best_env=PointGoalEnv(8, episode_steps=12))
    train(part.replace(resume=str(tmp_path / "part")), env=PointGoalEnv(16, episode_steps=12),
          best_env=PointGoalEnv(8, episode_steps=12))
    a, b = load_checkpoint(tmp_path / "whole" / BEST_NAME), load_checkpoint(tmp_path / "part" / BEST_NAME)
    assert a["best"] == b["best"] and a["iteration"] == b["iteration"]
    for name, tensor in a["agent"].items():
        assert torch.equal(tensor, b["agent"][name]), name


def test_best_settings_out_of_range():
    """A negative best_every or zero best_episodes is a ConfigError naming the field."""
    base = config(Path("/tmp"), "unused")
    with pytest.raises(ConfigError, match="best_every"):
        base.replace(best_every=-1)
    with pytest.raises(ConfigError, match="best_episodes"):
        base.replace(best_episodes=0)
