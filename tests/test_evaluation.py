"""Evaluation metrics (hand-worked cases), evaluate() against a step-by-step NumPy reference, the env config
each policy is scored on (a checkpoint's own, the baselines the first checkpoint's) and scripts/evaluate.py."""

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.config import REWARD_PRESETS
from gj_warp.errors import ConfigError
from gj_warp.evaluation import (
    evaluate, evaluate_policy, evaluate_suite, gap_balance, human_displacement, personal_space_intrusion,
    relative_performance, results_table,
)
from gj_warp.policies import make_policy
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.policy import CheckpointSource, policy_source
from gj_warp.ppo.trainer import train

from conftest import load_script

REPO = Path(__file__).resolve().parent.parent


def tiny_checkpoint(out, lstm=0, **env_fields):
    """Train a few PPO iterations on 4 envs of EnvConfig(**env_fields) into ``out``; returns ``out`` as a str."""
    cfg = TrainConfig(env=EnvConfig(num_envs=4, **env_fields),
                      ppo=PPOConfig(num_steps=8, seq_len=8, num_minibatches=2, update_epochs=1),
                      net=NetConfig(hidden=(16,), lstm_size=lstm), total_steps=64, out=str(out), progress=False,
                      best_every=0)
    train(cfg)
    return str(out)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Two tiny checkpoints on different tasks: 24-step episodes, 3 humans and a reward preset other than
    EnvConfig's default; and 36-step episodes with the defaults otherwise."""
    root = tmp_path_factory.mktemp("checkpoints")
    other = next(name for name in REWARD_PRESETS if name != EnvConfig().reward_preset)
    first = tiny_checkpoint(root / "first", episode_steps=24, num_humans=3, reward_preset=other)
    second = tiny_checkpoint(root / "second", episode_steps=36)
    return first, second, other


def polar(angles_deg, radius=1.0):
    a = np.radians(angles_deg)
    return np.stack([radius * np.cos(a), radius * np.sin(a)], -1)


def test_gap_balance_hand_worked():
    """K = 2 humans at 0° and 180°: 1 at 90°, 0.5 at 45°, 0 at a human's angle; K = 3 gaps of 90°, 90°, 180°."""
    # Robot at 90°: 90° ahead (to 180°) and 90° behind (to 0°) → 1 − 0/180 = 1.
    # Robot at 45°: 135° ahead, 45° behind → 1 − 90/180 = 0.5. Robot at 0°: 0 ahead → 1 − 180/180 = 0.
    # K = 3 at 0°, 90°, 180°: robot at 45° → 1; at 270° (mid of the 180° gap) → 1; at 200°: 160° ahead,
    # 20° behind → 1 − 140/180 = 0.2222.
    center = torch.tensor([[2.0, -1.0]])
    two = torch.tensor(polar([0, 180]), dtype=torch.float32)[None] + center[:, None]
    for robot_deg, expected in ((90, 1.0), (45, 0.5), (0, 0.0), (-90, 1.0), (135, 0.5)):
        robot = torch.tensor(polar([robot_deg], 0.4), dtype=torch.float32) + center
        assert gap_balance(robot, two, center).item() == pytest.approx(expected, abs=1e-5), robot_deg
    three = torch.tensor(polar([0, 90, 180]), dtype=torch.float32)[None] + center[:, None]
    for robot_deg, expected in ((45, 1.0), (270, 1.0), (200, 1 - 140 / 180)):
        robot = torch.tensor(polar([robot_deg], 0.7), dtype=torch.float32) + center
        assert gap_balance(robot, three, center).item() == pytest.approx(expected, abs=1e-5), robot_deg


def test_personal_space_intrusion_and_displacement_hand_worked():
    """Within 1.2 m of any human centre counts, 1.21 m does not; displacement sums |v_i|·dt over humans."""
    robot = torch.zeros(3, 2)
    humans = torch.tensor([[[1.19, 0.0], [0.0, -5.0]], [[1.21, 0.0], [0.0, -2.0]], [[9.0, 9.0], [0.0, 0.5]]])
    assert personal_space_intrusion(robot, humans).tolist() == [True, False, True]
    velocities = torch.tensor([[[3.0, 4.0], [0.0, 0.0]], [[0.0, 1.0], [-1.0, 0.0]]])
    # |(3, 4)| = 5 → 5·0.5 = 2.5; 1 + 1 = 2 → 1.0
    assert human_displacement(velocities, 0.5).tolist() == [2.5, 1.0]


def test_relative_performance_hand_worked():
    """100·(R − R_random)/(R_vector − R_random): halfway is 50, the random policy 0, the reference 100."""
    assert relative_performance(0.0, -1.0, 1.0) == 50.0
    assert relative_performance(-1.18, -1.18, 0.88) == 0.0
    assert relative_performance(0.88, -1.18, 0.88) == pytest.approx(100.0)
    assert math.isnan(relative_performance(0.3, 0.5, 0.5))


def reference_metrics(config, policy_name, episodes, seed):
    """The metrics the slow way: read every env's state to NumPy after every step and keep per-episode lists."""
    env = GroupJoinEnv(config, device="cpu")
    policy = make_policy(policy_name, env)
    n = env.num_envs
    quota = [episodes // n + (i < episodes % n) for i in range(n)]
    obs, _ = env.reset(seed=seed)
    prev = env.state.robot_pos.numpy().copy()
    running = [dict(path=0.0, intrusion=0, displacement=0.0) for _ in range(n)]
    finished = [[] for _ in range(n)]
    while any(len(finished[i]) < quota[i] for i in range(n)):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        done = (terminated | truncated).numpy()
        for i in range(n):
            src = info["final_state"] if done[i] else env.state
            robot, humans, vel = src["robot_pos"][i].numpy(), src["human_pos"][i].numpy(), src["human_vel"][i].numpy()
            running[i]["path"] += float(np.linalg.norm(robot - prev[i]))
            running[i]["intrusion"] += int((np.linalg.norm(humans - robot, axis=1) < 1.2).any())
            running[i]["displacement"] += float(np.linalg.norm(vel, axis=1).sum() * config.dt)
            if done[i]:
                if len(finished[i]) < quota[i]:
                    c = info["final_state"]["center"][i].numpy()
                    angles = np.degrees(np.arctan2(*(humans - c).T[::-1]))
                    robot_angle = np.degrees(np.arctan2(*(robot - c)[::-1]))
                    ccw = np.mod(angles - robot_angle, 360.0)
                    ahead, behind = ccw.min(), (360.0 - ccw).min()
                    finished[i].append(dict(running[i], success=bool(info["episode_success"][i]),
                                            ret=float(info["episode_return"][i]), length=int(info["episode_length"][i]),
                                            balance=1 - abs(ahead - behind) / (ahead + behind)))
                running[i] = dict(path=0.0, intrusion=0, displacement=0.0)
        prev = env.state.robot_pos.numpy().copy()
    eps = [e for per_env in finished for e in per_env]
    wins = [e for e in eps if e["success"]]
    return dict(episodes=len(eps), success_rate=np.mean([e["success"] for e in eps]),
                mean_return=np.mean([e["ret"] for e in eps]), path_length_m=np.mean([e["path"] for e in eps]),
                intrusion_steps=np.mean([e["intrusion"] for e in eps]),
                human_displacement_m=np.mean([e["displacement"] for e in eps]),
                time_to_join_s=np.mean([e["length"] for e in wins]) * config.dt if wins else math.nan,
                gap_balance=np.mean([e["balance"] for e in wins]) if wins else math.nan)


@pytest.mark.parametrize("policy_name", ["straight", "sfm"])
def test_evaluate_matches_stepwise_reference(policy_name):
    """evaluate() on 3 envs × 7 episodes (quotas 3, 2, 2) equals a per-step NumPy bookkeeping of the same run."""
    config = EnvConfig(num_envs=3, episode_steps=120)
    env = GroupJoinEnv(config, device="cpu")
    result = evaluate(env, make_policy(policy_name, env), 7, seed=5)
    expected = reference_metrics(config, policy_name, 7, seed=5)
    assert result.episodes == expected["episodes"] == 7
    for key in ("success_rate", "mean_return", "path_length_m", "intrusion_steps", "human_displacement_m",
                "time_to_join_s", "gap_balance"):
        value, want = getattr(result, key), expected[key]
        if isinstance(want, float) and math.isnan(want):
            assert math.isnan(value), key
        else:
            assert value == pytest.approx(want, rel=1e-4, abs=1e-5), key
    if policy_name == "straight":
        # the data reached the cases measured: episodes that joined and that ran out of time, intrusions
        assert 0.0 < result.success_rate < 1.0 and result.intrusion_steps > 0


def test_evaluate_demo_starts_and_table():
    """On the 8 demo starts straight joins every time; the table prints n/a for a missing reference."""
    result = evaluate_policy("straight", EnvConfig(), episodes=1000, demo=True)
    assert result.episodes == 8 and result.success_rate == 1.0
    assert 0.0 <= result.gap_balance <= 1.0 and result.path_length_m > 3.0
    table = results_table([result])
    assert table.splitlines()[0].startswith("| policy | episodes | success_rate |") and "n/a" in table


def test_evaluate_rejects_bad_episode_count():
    """episodes must be an int in [1, 1e6]."""
    env = GroupJoinEnv(EnvConfig(num_envs=2))
    with pytest.raises(ConfigError, match=re.escape("episodes = 0 is out of range; allowed: an int in [1, 1000000]")):
        evaluate(env, make_policy("random", env), 0)


@pytest.mark.parametrize("lstm", [0, 8])
def test_trained_checkpoint_evaluates_deterministically(tmp_path, lstm):
    """A checkpoint (feed-forward or LSTM) evaluates as a policy; the same seed gives the same numbers."""
    source = CheckpointSource(tiny_checkpoint(tmp_path / "run", lstm=lstm, episode_steps=30))
    first = evaluate_policy(source, source.env_config, episodes=6, num_envs=4)
    again = evaluate_policy(source, source.env_config, episodes=6, num_envs=4)
    same = lambda result: repr({k: v for k, v in result.row().items() if k != "wall_s"})  # repr: NaN equals NaN
    assert first.episodes == 6 and same(first) == same(again)
    with pytest.raises(ConfigError, match=re.escape("was trained with num_humans = 2; this env has num_humans = 3")):
        from gj_warp.ppo.policy import load_policy

        load_policy(tmp_path / "run", GroupJoinEnv(EnvConfig(num_envs=2, num_humans=3)))


def test_straight_at_speed_baseline():
    """'straight@V' drives toward C and settles near V m/s; a bad speed is refused with the allowed range."""
    env = GroupJoinEnv(EnvConfig(num_envs=4, center_range=0.0, robot_range=9.0, min_start_distance=8.0))
    policy = make_policy("straight@2", env)
    obs, _ = env.reset(seed=1)
    for _ in range(180):  # 3 s: the controller (time constant 40 steps) is up to speed, nobody has arrived
        obs, *_ = env.step(policy(obs))
    speed = env.state.robot_vel.norm(dim=1)
    assert torch.allclose(speed, torch.full_like(speed, 2.0), atol=0.1)
    with pytest.raises(ConfigError, match=re.escape("straight@ speed = 7.0 is out of range; allowed: (0, 5] m/s")):
        make_policy("straight@7", env)
    with pytest.raises(ConfigError, match=re.escape("policy 'straight@x': expected 'straight@<speed in m/s>'")):
        policy_source("straight@x")


def test_linger_baseline_holds_its_distance_and_never_joins():
    """'linger@D' parks D m from C (outside the ring, so it never joins); a bad distance is refused."""
    env = GroupJoinEnv(EnvConfig(num_envs=4, center_range=0.0, episode_steps=2000))
    policy = make_policy("linger@2.5", env)
    obs, _ = env.reset(seed=1)
    for _ in range(900):  # 15 s: from at most 12.7 m away at up to 2 m/s
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        assert not (terminated | truncated).any()
    distance = (env.state.robot_pos - env.state.center).norm(dim=1)
    assert torch.allclose(distance, torch.full_like(distance, 2.5), atol=0.05), distance
    with pytest.raises(ConfigError, match=re.escape("linger@ distance = 0.5 is out of range; allowed: (1, 20] m")):
        make_policy("linger@0.5", env)
    with pytest.raises(ConfigError, match=re.escape("policy 'linger@x': expected 'linger@<distance in m>'")):
        policy_source("linger@x")


def test_checkpoints_are_scored_on_their_own_config_and_baselines_on_the_first(checkpoints):
    """Each checkpoint runs its own episode length, humans and reward; the baselines the first checkpoint's."""
    first, second, other = checkpoints
    suite = evaluate_suite([CheckpointSource(first), CheckpointSource(second), "sfm"], episodes=4)
    for label, (a, b, sfm) in suite.items():
        tasks = [(r.env_config.episode_steps, r.env_config.num_humans, r.env_config.reward_preset) for r in (a, b, sfm)]
        assert tasks == [(24, 3, other), (36, 2, EnvConfig().reward_preset), (24, 3, other)], label
        # nobody reaches the group within 0.4 or 0.6 s of a start >= 2.5 m away: every episode runs to the limit
        assert (a.mean_length, b.mean_length, sfm.mean_length) == (24.0, 36.0, 24.0), label


def test_overrides_replace_the_checkpoints_config_for_every_policy(checkpoints):
    """An override (as --episode-steps gives) sets the episode length of checkpoints and baselines alike."""
    first, second, _ = checkpoints
    results = evaluate_suite([CheckpointSource(first), CheckpointSource(second), "sfm"], episodes=4,
                             overrides={"episode_steps": 40})["random episodes"]
    assert [r.env_config.episode_steps for r in results] == [40, 40, 40]
    assert [r.mean_length for r in results] == [40.0, 40.0, 40.0]
    assert results[1].env_config.num_humans == 2 and results[2].env_config.num_humans == 3


def test_relative_performance_references_run_on_each_results_task(checkpoints):
    """With a vector reference, the reference scores 100 and random 0, also on overridden episodes."""
    _, second, _ = checkpoints
    for overrides in (None, {"episode_steps": 40}):
        suite = evaluate_suite([CheckpointSource(second), "random"], episodes=4,
                               vector_reference=CheckpointSource(second), overrides=overrides)
        for label, (reference, random_result) in suite.items():
            assert reference.relative_performance == pytest.approx(100.0), (overrides, label)
            assert random_result.relative_performance == pytest.approx(0.0, abs=1e-9), (overrides, label)


def test_baselines_alone_run_on_envconfig_defaults():
    """With no checkpoint the baselines run on EnvConfig's defaults (and the overrides)."""
    (result,) = evaluate_suite(["straight"], episodes=2, overrides={"num_humans": 4})["random episodes"]
    assert result.env_config == EnvConfig().replace(num_humans=4, num_envs=2)


def test_evaluate_script_uses_the_checkpoints_config_unless_a_flag_overrides_it(checkpoints, capsys):
    """scripts/evaluate.py scores a 24-step checkpoint on 24-step episodes, on 40 with --episode-steps 40,
    and its table headers say which config each policy ran on."""
    first, _, other = checkpoints
    script = load_script("evaluate")
    own = script.main(script.EvaluateArgs(policies=(first, "sfm"), episodes=4))
    header = own.splitlines()[0]
    assert f"the baselines on {first}'s" in header
    assert f"episode_steps=24 (0.4 s), num_humans=3, reward_preset={other!r}, obs_mode='vector', obs_frame='robot'):" in header
    overridden = script.main(script.EvaluateArgs(policies=(first, "sfm"), episodes=4, episode_steps=40))
    header = overridden.splitlines()[0]
    assert "overridden by the flags: episode_steps=40" in header and "episode_steps=40 (0.667 s)" in header
    assert "episode_steps=24" not in overridden
    assert capsys.readouterr().out.count("**random episodes**") == 2


def test_evaluate_script_refuses_bad_input_naming_the_argument():
    """No policy, an unknown name and --episodes 0 are refused with what was expected, before any evaluation."""
    script = load_script("evaluate")
    with pytest.raises(ConfigError, match=re.escape(
            "EvaluateArgs.policies is empty; give at least one checkpoint (a run directory or a checkpoint file "
            "such as RUN/best.pt) or baseline (random, sfm, straight, straight@V, linger@D)")):
        script.EvaluateArgs(policies=())
    with pytest.raises(ConfigError, match=re.escape(
            "policy 'nosuchpolicy' is neither a baseline (random, sfm, straight, straight@V, linger@D) nor a checkpoint "
            "(a run directory or a checkpoint file such as RUN/best.pt): no such file or directory")):
        script.main(script.EvaluateArgs(policies=("sfm", "nosuchpolicy")))
    with pytest.raises(ConfigError, match=re.escape("EvaluateArgs.episodes = 0 is out of range; allowed: an int in [1, 1000000]")):
        script.EvaluateArgs(policies=("sfm",), episodes=0)
    with pytest.raises(ConfigError, match=re.escape(
            "EvaluateArgs.episodes = 1000000000000 is out of range; allowed: an int in [1, 1000000]")):
        script.EvaluateArgs(policies=("sfm",), episodes=10**12)
    with pytest.raises(ConfigError, match=re.escape("episodes = 0 is out of range; allowed: an int in [1, 1000000]")):
        evaluate_suite(["sfm"], episodes=0)


def test_evaluation_does_not_import_ppo():
    """gj_warp.evaluation and gj_warp.policies import nothing of gj_warp.ppo (ppo depends on them, not back)."""
    for module in ("evaluation", "policies"):
        tree = ast.parse((REPO / "gj_warp" / f"{module}.py").read_text())
        imported = [node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
        imported += [alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names]
        assert not [name for name in imported if name and name.startswith("gj_warp.ppo")], module
