"""The PPO trainer on PointGoalEnv (a tiny env with GroupJoinEnv's contract): learning, truncation
bootstrapping, exact resume, the NaN guard and config errors."""

import json
import re

import pytest
import torch

import gj_warp.ppo.trainer as trainer_module
from gj_warp.config import EnvConfig
from gj_warp.errors import CheckpointError, ConfigError, TrainingError
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.nan_guard import NanGuard
from gj_warp.ppo.networks import Agent
from gj_warp.ppo.run_log import without_timing
from gj_warp.ppo.trainer import train
from point_env import PointGoalEnv


def small_config(tmp_path, num_envs=16, num_steps=16, iterations=4, lstm=0, **ppo):
    ppo_fields = dict(dict(num_steps=num_steps, num_minibatches=4, update_epochs=2, learning_rate=3e-3,
                           seq_len=num_steps if lstm else 64), **ppo)
    return TrainConfig(env=EnvConfig(num_envs=num_envs), ppo=PPOConfig(**ppo_fields),
                       net=NetConfig(hidden=(32, 32), lstm_size=lstm), total_steps=num_envs * num_steps * iterations,
                       out=str(tmp_path / "run"), progress=False, checkpoint_every=1000)


def test_ppo_learns_point_goal_env(tmp_path):
    """Within 60 iterations of 32 envs × 32 steps, success goes from < 60% to ≥ 95% and episodes get twice as short."""
    cfg = small_config(tmp_path, num_envs=32, num_steps=32, iterations=60, anneal=False)
    result = train(cfg, env=PointGoalEnv(32, episode_steps=50))
    rows = [json.loads(line) for line in (result.run_dir / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 60 and result.finished and result.global_step == 60 * 32 * 32
    early = rows[:4]
    early_success = sum(r["success_rate"] * r["episodes"] for r in early) / sum(r["episodes"] for r in early)
    assert early_success < 0.6
    assert result.episode_window["success_rate"] >= 0.95
    assert rows[-1]["length_mean"] < 0.5 * min(r["length_mean"] for r in early)
    assert (result.run_dir / "learning_curve.png").stat().st_size > 1000


class ConstantRewardEnv(PointGoalEnv):
    """Reward 1 every step, never terminated, truncated every 4 steps: V = 1/(1 − γ) at every state, which
    only bootstrapping the truncated steps from V(final_obs) can learn (without it, V ≈ 1.53 for γ = 0.5)."""

    def step(self, actions):
        obs, reward, terminated, truncated, info = super().step(actions)
        reward.fill_(1.0)
        terminated.zero_()
        truncated.copy_(self.step_count == 0)  # respawned this step: the previous episode ran out of time
        self.pos.zero_()
        obs.copy_(self._observe(self._obs))
        info["final_obs"].copy_(obs)
        return obs, reward, terminated, truncated, info


@pytest.mark.parametrize("bootstrap", ["final_obs", "current_value"])
def test_truncated_episodes_bootstrap_their_value(tmp_path, bootstrap):
    """With γ = 0.5 and a reward of 1 per step, the learned value approaches 2 (not the 1.53 of cutting at truncation)."""
    cfg = small_config(tmp_path, num_envs=8, num_steps=16, iterations=40, gamma=0.5, gae_lambda=1.0,
                       clip_vloss=False, anneal=False, truncation_bootstrap=bootstrap, normalize_obs=False)
    env = ConstantRewardEnv(8, episode_steps=4, goal_radius=0.0)
    train(cfg, env=env)
    saved = load_checkpoint(tmp_path / "run")
    agent = Agent(4, 2, cfg.net)
    agent.load_state_dict(saved["agent"])
    value = agent.value.step(torch.zeros(1, 4), None)[0].item()
    assert value == pytest.approx(2.0, abs=0.1)


@pytest.mark.parametrize("lstm", [0, 8])
def test_resume_continues_exactly(tmp_path, lstm):
    """A run stopped after 2 of 4 iterations and resumed gives the same metrics and weights as an uninterrupted one."""
    whole = small_config(tmp_path / "whole", lstm=lstm)
    train(whole, env=PointGoalEnv(16, episode_steps=12))
    part = small_config(tmp_path / "part", lstm=lstm)
    first = train(part.replace(stop_after_iterations=2), env=PointGoalEnv(16, episode_steps=12))
    assert first.iteration == 2 and not first.finished
    resumed = train(part.replace(resume=str(tmp_path / "part" / "run")), env=PointGoalEnv(16, episode_steps=12))
    assert resumed.finished and resumed.iteration == 4
    rows_whole = [json.loads(x) for x in (tmp_path / "whole/run/metrics.jsonl").read_text().splitlines()]
    rows_part = [json.loads(x) for x in (tmp_path / "part/run/metrics.jsonl").read_text().splitlines()]
    assert len(rows_part) == 4 and rows_whole[-1]["episodes"] > 0
    assert without_timing(rows_part) == without_timing(rows_whole)
    a, b = load_checkpoint(tmp_path / "whole/run"), load_checkpoint(tmp_path / "part/run")
    for name, tensor in a["agent"].items():
        assert torch.equal(tensor, b["agent"][name]), name
    assert torch.equal(a["normalizer"]["var"], b["normalizer"]["var"])


@pytest.mark.parametrize("lstm", [0, 8])
def test_update_replays_exactly_what_the_rollout_computed(tmp_path, lstm):
    """With one minibatch and one epoch the loss sees the rollout's own parameters: ratio 1, KL 0, no clipping,
    so storage, normalisation and (for LSTMs) the stored initial states and episode resets are consistent."""
    cfg = small_config(tmp_path, lstm=lstm, iterations=3, num_minibatches=1, update_epochs=1)
    train(cfg, env=PointGoalEnv(16, episode_steps=5))
    rows = [json.loads(x) for x in (tmp_path / "run/metrics.jsonl").read_text().splitlines()]
    assert sum(r["episodes"] for r in rows) > 16  # episodes ended inside the sequences
    for row in rows:
        assert abs(row["approx_kl"]) < 1e-6 and row["clipfrac"] == 0.0


def test_resume_refuses_a_different_config(tmp_path):
    """Resuming with a changed learning setting raises ConfigError naming the field."""
    cfg = small_config(tmp_path, iterations=2)
    train(cfg.replace(stop_after_iterations=1), env=PointGoalEnv(16))
    changed = cfg.replace(seed=3, resume=str(tmp_path / "run"))
    with pytest.raises(ConfigError, match=re.escape("config must match; differs: seed (3 here, 0 saved)")):
        train(changed, env=PointGoalEnv(16))


def test_nan_observation_stops_training_and_keeps_last_checkpoint(tmp_path):
    """A NaN observation in iteration 3 raises TrainingError saying where; the iteration-2 checkpoint still loads."""
    cfg = small_config(tmp_path, iterations=6).replace(checkpoint_every=2)
    env = PointGoalEnv(16, nan_after_steps=2 * 16 + 5)  # the 5th step of iteration 3 returns NaN: input at step 5
    message = "non-finite observation from the environment in the rollout of iteration 3 (first at step 5, env 0)"
    with pytest.raises(TrainingError, match=re.escape(message)):
        train(cfg, env=env)
    saved = load_checkpoint(tmp_path / "run")
    assert saved["iteration"] == 2
    assert all(torch.isfinite(t).all() for t in saved["agent"].values())


def test_nan_loss_is_reported_with_its_minibatch(tmp_path, monkeypatch):
    """A loss that turns NaN in iteration 2 (epoch 1, minibatch 3) is named, before any checkpoint of iteration 2."""
    calls = {"n": 0}
    real_loss = trainer_module.ppo_loss

    def poisoned(*args, **kwargs):
        loss, metrics = real_loss(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 8 + 4 + 4:  # iteration 2 (8 minibatches each), epoch 1, minibatch 3
            metrics["v_loss"] = metrics["v_loss"] * float("nan")
            loss = loss * float("nan")
        return loss, metrics

    monkeypatch.setattr(trainer_module, "ppo_loss", poisoned)
    cfg = small_config(tmp_path, iterations=3).replace(checkpoint_every=1)
    with pytest.raises(TrainingError, match=re.escape("non-finite loss in the update of iteration 2 (epoch 1, minibatch 3)")):
        train(cfg, env=PointGoalEnv(16))
    assert load_checkpoint(tmp_path / "run")["iteration"] == 1


def test_nan_guard_names_the_parameter_with_a_bad_gradient():
    """The guard's gradient report names the parameter whose gradient norm is not finite."""
    params = [("policy.head.weight", torch.zeros(2)), ("log_std", torch.zeros(2))]
    guard = NanGuard(params, num_minibatches=4, device=torch.device("cpu"))
    for minibatch in range(6):  # epoch 0 and the first two of epoch 1: finite
        guard.watch_minibatch(torch.zeros(3), torch.tensor([0.5, 1.0]))
    guard.watch_minibatch(torch.zeros(3), torch.tensor([1.0, float("inf")]))
    guard.watch_minibatch(torch.zeros(3), torch.tensor([float("nan"), float("nan")]))
    flags = guard.flags(torch.zeros(2, 2, 1), torch.zeros(2, 2)).tolist()
    with pytest.raises(TrainingError, match=re.escape(
            "non-finite gradient in the update of iteration 9 (epoch 1, minibatch 2) in log_std")):
        guard.check(flags, 9, torch.zeros(2, 2, 1), torch.zeros(2, 2))


def test_nan_guard_locates_a_single_bad_reward():
    """One NaN reward among finite ones is reported at its step and env."""
    guard = NanGuard([("log_std", torch.zeros(2))], num_minibatches=1, device=torch.device("cpu"))
    rewards = torch.zeros(8, 3)
    rewards[5, 2] = float("nan")
    flags = guard.flags(torch.zeros(8, 3, 4), rewards).tolist()
    with pytest.raises(TrainingError, match=re.escape(
            "non-finite reward from the environment in the rollout of iteration 4 (first at step 5, env 2)")):
        guard.check(flags, 4, torch.zeros(8, 3, 4), rewards)


def test_config_errors_name_field_value_and_range(tmp_path):
    """Bad PPO settings raise ConfigError naming the field, the value and what is allowed."""
    with pytest.raises(ConfigError, match=re.escape("PPOConfig.gamma = 1.5 is out of range; allowed: [0, 1]")):
        PPOConfig(gamma=1.5)
    with pytest.raises(ConfigError, match=re.escape("PPOConfig.num_minibatches = 3 does not divide the 256 samples")):
        TrainConfig(env=EnvConfig(num_envs=16), ppo=PPOConfig(num_steps=16, num_minibatches=3))
    with pytest.raises(ConfigError, match=re.escape("PPOConfig.num_steps = 32 is not allowed with an LSTM; "
                                                    "expected a multiple of seq_len = 64")):
        TrainConfig(ppo=PPOConfig(num_steps=32), net=NetConfig(lstm_size=64))
    with pytest.raises(ConfigError, match=re.escape("NetConfig.hidden = () is not allowed")):
        NetConfig(hidden=())
    with pytest.raises(ConfigError, match=re.escape("NetConfig.encoder_bf16 must be a bool, got 'yes'")):
        NetConfig(encoder_bf16="yes")
    with pytest.raises(ConfigError, match=re.escape("TrainConfig.tf32 must be a bool, got 1")):
        TrainConfig(tf32=1)
    with pytest.raises(CheckpointError, match=re.escape("no checkpoint at")):
        load_checkpoint(tmp_path / "nothing")


def run_files(run):
    return {p.name: p.read_bytes() for p in sorted(run.iterdir())}


def test_fresh_run_into_an_existing_run_is_refused_and_leaves_it_untouched(tmp_path):
    """Training again into a run's directory without --resume raises ConfigError naming --resume and --overwrite;
    every file of the run keeps its bytes."""
    cfg = small_config(tmp_path, iterations=2)
    train(cfg, env=PointGoalEnv(16))
    run = tmp_path / "run"
    before = run_files(run)
    assert {"checkpoint.pt", "metrics.jsonl", "learning_curve.png", "config.json"} <= set(before)
    message = (f"{run} already holds a run (checkpoint.pt, metrics.jsonl); continue it with --resume {run}, "
               "or start it over with --overwrite (TrainConfig.overwrite)")
    with pytest.raises(ConfigError, match=re.escape(message)):
        train(cfg.replace(seed=1), env=PointGoalEnv(16))
    (run / "checkpoint.pt").unlink()  # killed before its first checkpoint: nothing to resume, metrics to lose
    with pytest.raises(ConfigError, match=re.escape(f"{run} already holds a run (metrics.jsonl); it has no "
                                                    "checkpoint.pt; start it over with --overwrite")):
        train(cfg, env=PointGoalEnv(16))
    assert run_files(run) == {k: v for k, v in before.items() if k != "checkpoint.pt"}


def test_overwrite_starts_the_run_over(tmp_path):
    """--overwrite removes the earlier run's files (a stale best.pt and episode log too) and trains as in a new folder;
    with --resume it is a ConfigError."""
    cfg = small_config(tmp_path, iterations=2)
    train(cfg.replace(seed=1), env=PointGoalEnv(16))
    for stale in ("best.pt", "episodes-from-iteration-1.mcap"):
        (tmp_path / "run" / stale).write_bytes(b"from the earlier run")
    train(cfg.replace(overwrite=True), env=PointGoalEnv(16))
    train(cfg.replace(out=str(tmp_path / "fresh")), env=PointGoalEnv(16))
    assert sorted(run_files(tmp_path / "run")) == sorted(run_files(tmp_path / "fresh"))
    read = lambda d: [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    assert without_timing(read(tmp_path / "run")) == without_timing(read(tmp_path / "fresh"))
    with pytest.raises(ConfigError, match=re.escape("TrainConfig.overwrite = True starts over, TrainConfig.resume = "
                                                    "'x' continues; choose one")):
        cfg.replace(overwrite=True, resume="x")


def test_resume_may_raise_total_steps_and_continues_exactly(tmp_path):
    """Without annealing, a finished 2-iteration run extended to 4 equals an uninterrupted 4-iteration run exactly."""
    whole = small_config(tmp_path / "whole", iterations=4, anneal=False)
    train(whole, env=PointGoalEnv(16, episode_steps=12))
    short = small_config(tmp_path / "part", iterations=2, anneal=False)
    assert train(short, env=PointGoalEnv(16, episode_steps=12)).finished
    longer = short.replace(total_steps=whole.total_steps, resume=str(tmp_path / "part" / "run"))
    result = train(longer, env=PointGoalEnv(16, episode_steps=12))
    assert result.finished and (result.start_iteration, result.iteration) == (2, 4)
    read = lambda d: [json.loads(x) for x in (d / "run" / "metrics.jsonl").read_text().splitlines()]
    assert without_timing(read(tmp_path / "part")) == without_timing(read(tmp_path / "whole"))
    a, b = load_checkpoint(tmp_path / "whole/run"), load_checkpoint(tmp_path / "part/run")
    for name, tensor in a["agent"].items():
        assert torch.equal(tensor, b["agent"][name]), name
    assert b["config"].total_steps == whole.total_steps


def test_raised_total_steps_decays_the_schedules_over_the_new_total(tmp_path):
    """Iterations 1-2 of 2 use the short schedule, 3-4 the one over 4 iterations; lowering total_steps is refused."""
    cfg = small_config(tmp_path, iterations=2)  # lr 3e-3, clip 0.2 → 0.1, entropy 1e-3 → 1e-5
    train(cfg, env=PointGoalEnv(16))
    resume = cfg.replace(total_steps=2 * cfg.total_steps, resume=str(tmp_path / "run"))
    train(resume, env=PointGoalEnv(16))
    rows = [json.loads(x) for x in (tmp_path / "run/metrics.jsonl").read_text().splitlines()]
    # frac = 1 − (iteration − 1) / iterations: 1, 1/2 over 2 iterations; then 1 − 2/4 = 1/2, 1 − 3/4 = 1/4 over 4
    fracs = [1.0, 0.5, 0.5, 0.25]
    assert [r["learning_rate"] for r in rows] == pytest.approx([3e-3 * f for f in fracs])
    assert [r["clip_coef"] for r in rows] == pytest.approx([0.1 + 0.1 * f for f in fracs])
    assert [r["ent_coef"] for r in rows] == pytest.approx([1e-5 + (1e-3 - 1e-5) * f for f in fracs])
    lower = cfg.replace(total_steps=cfg.total_steps // 2, resume=str(tmp_path / "run"))
    with pytest.raises(ConfigError, match=re.escape(
            "--resume may raise TrainConfig.total_steps but not lower it: 256 here, 1024 saved (pass --total-steps "
            "1024 or more; --stop-after-iterations stops a run early)")):
        train(lower, env=PointGoalEnv(16))


def test_resuming_a_finished_run_says_it_is_complete(tmp_path):
    """Resuming a finished run trains nothing and its summary says so, without the NaNs of an empty window."""
    cfg = small_config(tmp_path, iterations=2)
    train(cfg, env=PointGoalEnv(16))
    before = (tmp_path / "run" / "checkpoint.pt").read_bytes()
    result = train(cfg.replace(resume=str(tmp_path / "run")), env=PointGoalEnv(16))
    assert result.finished and (result.start_iteration, result.iteration) == (2, 2)
    assert result.summary_line("quick") == (f"quick: already complete (2 iterations, 512 env steps); nothing to train "
                                            f"(a larger --total-steps extends it); files in {tmp_path / 'run'}")
    assert (tmp_path / "run" / "checkpoint.pt").read_bytes() == before


def test_summary_without_finished_episodes_has_no_nan(tmp_path):
    """A run in which no episode ended says 'no episode ended' instead of 'success nan, return nan'."""
    cfg = small_config(tmp_path, iterations=1)
    result = train(cfg, env=PointGoalEnv(16, episode_steps=100, goal_radius=0.0))
    line = result.summary_line("quick")
    assert "last iterations: no episode ended; files in" in line and "nan" not in line


def test_stale_temporaries_of_a_killed_write_are_removed(tmp_path):
    """Temporaries a killed process left beside the run's files go at the next start; other files stay."""
    cfg = small_config(tmp_path, iterations=2)
    train(cfg.replace(stop_after_iterations=1), env=PointGoalEnv(16))
    run = tmp_path / "run"
    stale = [".learning_curve.png.k3j_x9qa.tmp.png", ".checkpoint.pt.a1b2c3d4.tmp", ".metrics.jsonl.zz99aa11.tmp"]
    kept = ["notes.tmp", ".learning_curve.png.keep", "my.checkpoint.pt.1.tmp"]
    for name in stale + kept:
        (run / name).write_bytes(b"x")
    train(cfg.replace(resume=str(run)), env=PointGoalEnv(16))
    names = {p.name for p in run.iterdir()}
    assert not names & set(stale) and set(kept) <= names


def test_curve_writer_redraws_at_most_every_interval_and_always_at_the_end(monkeypatch, tmp_path):
    """CurveWriter draws at the first checkpoint, then only after every_s seconds, and always at the final one."""
    import gj_warp.ppo.run_log as run_log

    drawn = []
    monkeypatch.setattr(run_log, "plot_learning_curve", lambda rows, path, title="": drawn.append(len(rows)))
    times = iter([0.0, 10.0, 29.9, 30.0, 45.0, 50.0])
    curve = run_log.CurveWriter(tmp_path / "c.png", every_s=30.0, clock=lambda: next(times))
    finals = [False, False, False, False, False, True]
    assert [curve.update([{}] * (i + 1), final) for i, final in enumerate(finals)] == [True, False, False, True,
                                                                                     False, True]
    assert drawn == [1, 4, 6]


def test_training_redraws_the_curve_at_its_first_and_last_checkpoint_only_when_fast(tmp_path, monkeypatch):
    """Four iterations checkpointed every iteration, at a clock that stands still, draw the curve twice, not four times."""
    import functools

    import gj_warp.ppo.run_log as run_log

    drawn = []
    monkeypatch.setattr(run_log, "plot_learning_curve", lambda rows, path, title="": drawn.append(len(rows)))
    # a stopped clock: however slow the host, no 30 s pass between checkpoints
    monkeypatch.setattr(trainer_module, "CurveWriter", functools.partial(run_log.CurveWriter, clock=lambda: 0.0))
    cfg = small_config(tmp_path, iterations=4).replace(checkpoint_every=1)
    result = train(cfg, env=PointGoalEnv(16, episode_steps=20))
    assert result.finished and drawn == [1, 4]
