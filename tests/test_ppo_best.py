"""best.pt: the sliding window of training episodes on hand-worked numbers, and the trainer keeping the
checkpoint of the best window (against the run's own metrics, a run stopped there, and a resumed run)."""

import json

import pytest
import torch

from gj_warp.config import EnvConfig
from gj_warp.errors import ConfigError
from gj_warp.ppo.best import BEST_NAME, BestTracker
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.point_env import PointGoalEnv
from gj_warp.ppo.trainer import train


def test_window_keeps_whole_iterations_of_at_least_window_episodes():
    """Window 4 over iterations of 2, 1, 3, 0, 4, 4 episodes: full from the third, best 2/4 then 4/4, not 3/4."""
    best = BestTracker(4)
    iterations = [(2, 2, 1.0), (1, 1, 0.0), (3, 1, 0.0), (0, 0, 0.0), (4, 4, 4.0), (4, 3, 8.0)]
    kept = [best.update(i, 10 * i, *stats) for i, stats in enumerate(iterations, 1)]
    assert kept == [False, False, True, False, True, False]
    assert best.summary() == {"iteration": 5, "global_step": 50, "episodes": 4, "success_rate": 1.0,
                              "return_mean": 1.0}
    assert list(best.recent) == [(4, 3.0, 8.0)]  # the last iteration alone is a full window


def test_equal_success_goes_to_the_higher_return():
    """Two full windows at 100 % success: the later one is kept only when its mean return is higher."""
    best = BestTracker(2)
    assert best.update(1, 1, 2, 2, 1.0) and not best.update(2, 2, 2, 2, 0.5) and best.update(3, 3, 2, 2, 1.5)
    assert best.summary()["iteration"] == 3 and best.return_mean == pytest.approx(0.75)


def config(tmp_path, name, iterations=6, **top):
    return TrainConfig(env=EnvConfig(num_envs=16), ppo=PPOConfig(num_steps=16, num_minibatches=4, update_epochs=2,
                                                                 learning_rate=3e-3),
                       net=NetConfig(hidden=(32, 32)), total_steps=16 * 16 * iterations, out=str(tmp_path / name),
                       progress=False, checkpoint_every=1000, best_window=24, **top)


def best_from_rows(rows, window):
    """The best window recomputed from metrics.jsonl the way best.py defines it."""
    tracker = BestTracker(window)
    for row in rows:
        episodes = row["episodes"]
        if episodes:
            tracker.update(row["iteration"], row["global_step"], episodes, row["success_rate"] * episodes,
                           row["return_mean"] * episodes)
    return tracker.summary()


class ShrinkingGoalEnv(PointGoalEnv):
    """PointGoalEnv whose goal disappears after 3 iterations of 16 steps: success drops to 0 from then on."""

    def step(self, actions):
        self.goal_radius = 0.5 if self.total_steps < 48 else 0.0
        return super().step(actions)


def test_trainer_keeps_the_checkpoint_of_the_best_window(tmp_path):
    """When success drops late, best.pt is an early checkpoint: its window matches the metrics, and its weights
    equal those of the same run stopped at that iteration."""
    train(config(tmp_path, "whole"), env=ShrinkingGoalEnv(16, episode_steps=12))
    rows = [json.loads(x) for x in (tmp_path / "whole/metrics.jsonl").read_text().splitlines()]
    saved = load_checkpoint(tmp_path / "whole" / BEST_NAME)
    expected = best_from_rows(rows, 24)
    assert expected["iteration"] <= 4 and expected["success_rate"] > 0.2 and rows[-1]["success_rate"] == 0.0
    assert {k: saved["best"][k] for k in ("iteration", "global_step", "episodes")} == \
           {k: expected[k] for k in ("iteration", "global_step", "episodes")}
    assert saved["best"]["success_rate"] == pytest.approx(expected["success_rate"])
    assert saved["iteration"] == expected["iteration"]
    stopped = config(tmp_path, "stopped").replace(stop_after_iterations=saved["iteration"])
    train(stopped, env=ShrinkingGoalEnv(16, episode_steps=12))
    there = load_checkpoint(tmp_path / "stopped")
    for name, tensor in saved["agent"].items():
        assert torch.equal(tensor, there["agent"][name]), name


def test_resumed_run_keeps_the_same_best_checkpoint(tmp_path):
    """Stopped after 2 of 6 iterations and resumed, the run ends with the best.pt of an uninterrupted run."""
    train(config(tmp_path, "whole"), env=PointGoalEnv(16, episode_steps=12))
    part = config(tmp_path, "part")
    train(part.replace(stop_after_iterations=2), env=PointGoalEnv(16, episode_steps=12))
    train(part.replace(resume=str(tmp_path / "part")), env=PointGoalEnv(16, episode_steps=12))
    a, b = load_checkpoint(tmp_path / "whole" / BEST_NAME), load_checkpoint(tmp_path / "part" / BEST_NAME)
    assert a["best"] == b["best"] and a["iteration"] == b["iteration"]
    for name, tensor in a["agent"].items():
        assert torch.equal(tensor, b["agent"][name]), name


def test_best_window_off_and_out_of_range(tmp_path):
    """best_window = 0 writes no best.pt; a negative window is a ConfigError naming the field."""
    train(config(tmp_path, "off", iterations=2).replace(best_window=0), env=PointGoalEnv(16, episode_steps=12))
    assert not (tmp_path / "off" / BEST_NAME).exists()
    with pytest.raises(ConfigError, match="best_window"):
        config(tmp_path, "bad").replace(best_window=-1)
