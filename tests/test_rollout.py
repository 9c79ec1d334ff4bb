"""run_episodes' counting and scripts/rollout.py, logging included."""

import dataclasses

import pytest

import gj_warp.cli.rollout as rollout_script
from gj_warp import ConfigError, EnvConfig, GroupJoinEnv
from gj_warp.episodes import read_episodes
from gj_warp.policies import make_policy
from gj_warp.rollout import run_episodes


def test_summary_counts_exactly_the_requested_episodes():
    """With episodes=E the summary averages exactly E finished episodes; term returns add up to the return."""
    env = GroupJoinEnv(EnvConfig(num_envs=6, episode_steps=20), device="cpu")
    env.reset(seed=0)
    summary = run_episodes(env, make_policy("random", env, seed=0), episodes=9)
    assert summary.episodes == 9
    assert summary.mean_length == pytest.approx(20.0)
    assert sum(summary.term_returns.values()) == pytest.approx(summary.mean_return, abs=1e-4)


def test_straight_joins_from_every_demo_start():
    """Full speed at C reaches the group from each of the 8 demo starts within the episode."""
    env = GroupJoinEnv(EnvConfig(num_envs=8, spawn="demo"), device="cpu")
    env.reset(seed=0)
    summary = run_episodes(env, make_policy("straight", env), episodes=8, first_only=True)
    assert summary.episodes == 8 and summary.success_rate == 1.0 and summary.mean_length < 300


def test_rollout_script_logs_episodes(tmp_path, capsys):
    """--log-envs K --out DIR writes DIR/episodes.mcap with the complete episodes of envs 0..K-1, none dropped."""
    args = rollout_script.RolloutArgs(policy="straight", demo=True, log_envs=2, out=str(tmp_path))
    rollout_script.main(args)
    printed = capsys.readouterr().out
    assert "dropped 0 env-steps" in printed and "success rate  1.000" in printed
    episodes = read_episodes(tmp_path / "episodes.mcap")
    assert sorted({e.env_id for e in episodes}) == [0, 1]
    first = [e for e in episodes if e.episode == 0]
    assert len(first) == 2 and all(e.summary.finished and e.summary.success for e in first)


def test_rollout_script_refuses_to_replace_an_earlier_log_unless_overwrite(tmp_path, capsys):
    """A second --log-envs rollout into one --out is refused before it runs; --overwrite replaces the log."""
    args = rollout_script.RolloutArgs(policy="straight", demo=True, log_envs=1, out=str(tmp_path))
    (tmp_path / "episodes.mcap").write_bytes(b"an earlier log")
    with pytest.raises(ConfigError) as err:
        rollout_script.main(args)
    assert str(err.value) == (f"{tmp_path / 'episodes.mcap'} already holds an episode log; pass --overwrite to "
                              "replace it, or another --out")
    assert (tmp_path / "episodes.mcap").read_bytes() == b"an earlier log" and capsys.readouterr().out == ""
    rollout_script.main(dataclasses.replace(args, overwrite=True))
    assert {e.env_id for e in read_episodes(tmp_path / "episodes.mcap")} == {0}


def test_rollout_script_log_needs_out():
    """--log-envs without --out is a ConfigError."""
    with pytest.raises(ConfigError, match="--log-envs needs --out DIR"):
        rollout_script.main(rollout_script.RolloutArgs(policy="sfm", demo=True, log_envs=1))


def test_rollout_script_keeps_log_episodes_as_the_old_name_of_log_envs():
    """--log-episodes, the flag's old name, still parses, to log_envs."""
    import tyro

    args = tyro.cli(rollout_script.RolloutArgs, args=["sfm", "--log-episodes", "3", "--out", "x"])
    assert args.log_envs == 3 and tyro.cli(rollout_script.RolloutArgs, args=["--log-envs", "2"]).log_envs == 2
