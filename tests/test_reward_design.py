"""The default task's reward on constructed episodes: a prompt polite join scores highest (SPEC §5 and
gj_warp/config.py's 'polite' preset), while the thesis' v0.2a pays a slow approach more than a prompt join."""

import numpy as np
import pytest
import torch

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.policies import track_velocity

# C = (0, 0), humans at (±1, 0): the gap bisector is the y axis. From (−3.5, −3.5) the straight line to C
# passes 0.77 m from human 0 (inside its 1.2 m personal space); going first along y = −3.5 to the bisector and
# then up it stays more than 1.2 m from both.
START = (-3.5, -3.5)
HUMANS = ((-1.0, 0.0), (1.0, 0.0))
BESIDE_SLOT = (0.0, -3.5)
LINGER_AT = (-1.8, -1.8)  # 2.5 m from C, 1.97 m from human 0


def episode_return(preset: str, behaviour: str, speed: float, start=START, steps: int = 1200) -> tuple[float, bool, int]:
    """(return, joined, steps inside a personal space) of one scripted episode from ``start``."""
    env = GroupJoinEnv(EnvConfig(num_envs=1, reward_preset=preset, episode_steps=steps), device="cpu")
    env.set_state(robot_pos=[start], robot_vel=[[0.0, 0.0]], center=[[0.0, 0.0]], human_pos=[HUMANS],
                  human_vel=np.zeros((1, 2, 2)))
    waypoint = {"polite": BESIDE_SLOT, "linger": LINGER_AT}.get(behaviour)
    total, inside = 0.0, 0
    for _ in range(steps):
        robot = env.state.robot_pos[0]
        if waypoint is not None and (robot - torch.tensor(waypoint)).norm() < 0.05 and behaviour == "polite":
            waypoint = None  # at the slot: straight in
        if waypoint is None and behaviour == "polite":
            # up the bisector x = 0, steering back onto it
            desired = torch.stack([-2.0 * robot[0], torch.tensor(speed)])
        else:
            target = torch.tensor(waypoint) if waypoint is not None else env.state.center[0]
            error = target - robot
            # slow down in time to stop at a waypoint (the robot brakes at most 3 m/s²; plan with 2)
            desired = error / error.norm().clamp_min(1e-6) * min(speed, (4.0 * float(error.norm())) ** 0.5)
        _, reward, terminated, truncated, info = env.step(track_velocity(env, desired[None], 10.0))
        total += float(reward[0])
        humans = env.state.human_pos[0] if not terminated[0] else info["final_state"]["human_pos"][0]
        robot = env.state.robot_pos[0] if not terminated[0] else info["final_state"]["robot_pos"][0]
        inside += int(bool(((humans - robot).norm(dim=1) < 1.2).any()))
        if terminated[0] or truncated[0]:
            return total, bool(terminated[0]), inside
    raise AssertionError("the episode did not end")


@pytest.fixture(scope="module")
def polite_returns():
    return {name: episode_return("polite", *how) for name, how in {
        "polite join": ("polite", 3.0), "slow polite join": ("polite", 1.0),
        "direct through personal space": ("direct", 3.0), "linger": ("linger", 3.0)}.items()}


def test_constructed_episodes_reach_what_they_claim(polite_returns):
    """The scripted episodes are what their names say: joins join, the polite ones never enter a personal space."""
    r = polite_returns
    assert r["polite join"][1] and r["slow polite join"][1] and r["direct through personal space"][1]
    assert not r["linger"][1]
    assert r["polite join"][2] == 0 and r["slow polite join"][2] == 0 and r["linger"][2] == 0
    assert r["direct through personal space"][2] >= 10


def test_polite_join_scores_highest_under_the_default_reward(polite_returns):
    """Under 'polite' a prompt polite join beats the direct path through a personal space, a slow join and lingering."""
    assert EnvConfig().reward_preset == "polite"
    best = polite_returns["polite join"][0]
    for name in ("direct through personal space", "slow polite join", "linger"):
        assert best > polite_returns[name][0] + 0.2, (name, polite_returns)


def test_thesis_reward_pays_a_slow_approach_more_than_a_prompt_join():
    """Under v0.2a (whose ego bonus exceeds the step cost) the same polite path scores higher at 1 m/s than at
    3 m/s: why v0.2a is not the default task."""
    prompt, joined, _ = episode_return("v0.2a", "polite", 3.0)
    slow, joined_slow, _ = episode_return("v0.2a", "polite", 1.0)
    assert joined and joined_slow
    assert slow > prompt, (slow, prompt)
