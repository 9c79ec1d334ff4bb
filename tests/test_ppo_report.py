"""The evaluation a training run ends with (gj_warp.ppo.report.final_evaluation) and scripts/train.py's flag for it."""

import re
import sys

import pytest

from gj_warp.config import EnvConfig
from gj_warp.errors import ConfigError
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.report import final_evaluation
from gj_warp.ppo.trainer import train

from conftest import load_script



def table_rows(markdown):
    """The cells of a markdown table's body rows, first column first."""
    lines = [line for line in markdown.splitlines() if line.startswith("| ")]
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[1:]]


def test_final_evaluation_puts_the_final_policy_beside_straight_and_sfm(tmp_path):
    """One row each for the run's checkpoint, straight and sfm, with success, return and intrusion steps, on
    the run's own episode length."""
    cfg = TrainConfig(env=EnvConfig(num_envs=4, episode_steps=24),
                      ppo=PPOConfig(num_steps=8, num_minibatches=2, update_epochs=1), net=NetConfig(hidden=(16,)),
                      total_steps=64, out=str(tmp_path / "run"), progress=False, best_every=0)
    result = train(cfg)
    markdown = final_evaluation(cfg, result.run_dir, episodes=4)
    assert "4 random episodes (seed 12345) of the run's own config, episode_steps=24 (0.4 s)" in markdown
    header = next(line for line in markdown.splitlines() if line.startswith("| policy"))
    assert header == ("| policy | episodes | success_rate | mean_return | intrusion_steps | time_to_join_s | "
                      "human_displacement_m |")
    assert [row[:2] for row in table_rows(markdown)] == [[str(result.run_dir), "4"], ["straight", "4"], ["sfm", "4"]]


def test_train_script_reads_its_final_eval_flag():
    """--final-eval-episodes is taken out of argv before TrainConfig's parser sees it; 200 by default, 0 is off."""
    script = load_script("train")
    assert script.final_eval_episodes(["quick", "--seed", "1"]) == (200, ["quick", "--seed", "1"])
    assert script.final_eval_episodes(["quick", "--final-eval-episodes", "0", "-s", "1"]) == (0, ["quick", "-s", "1"])
    assert script.final_eval_episodes(["quick", "--final-eval-episodes=7"]) == (7, ["quick"])
    with pytest.raises(ConfigError, match=re.escape("--final-eval-episodes = -1 is out of range; allowed: 0 (off)")):
        script.final_eval_episodes(["quick", "--final-eval-episodes", "-1"])


@pytest.mark.filterwarnings("ignore:Unable to enable fault handler")  # torchrun's @record under pytest's capture
def test_train_script_ends_with_the_final_evaluation(tmp_path, monkeypatch, capsys):
    """scripts/train.py quick, shrunk to one iteration, prints the final policy's table beside straight and sfm."""
    script = load_script("train")
    monkeypatch.setattr(sys, "argv", ["train.py", "quick", "--num-envs", "4", "--total-steps", "128",
                                      "--episode-steps", "24", "--out", str(tmp_path / "run"), "--no-progress",
                                      "--final-eval-episodes", "4"])
    script.main()
    printed = capsys.readouterr().out
    assert "Final policy (deterministic) next to the baselines, 4 random episodes" in printed
    assert [row[0] for row in table_rows(printed)] == [str(tmp_path / "run"), "straight", "sfm"]
