"""Run a policy for a number of episodes on a batched env and summarise what happened, term by term."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gj_warp.config import REWARD_TERMS


@dataclass
class RolloutSummary:
    episodes: int
    success_rate: float
    mean_return: float
    mean_length: float
    term_returns: dict[str, float]
    env_steps: int

    def lines(self) -> list[str]:
        out = [
            f"episodes      {self.episodes}",
            f"success rate  {self.success_rate:.3f}",
            f"mean return   {self.mean_return:.4f}",
            f"mean length   {self.mean_length:.1f} steps",
            "mean return per reward term:",
        ]
        out += [f"  {name:<26} {value:+.4f}" for name, value in self.term_returns.items()]
        return out


def run_episodes(env, policy, episodes: int, first_only: bool = False, on_step=None) -> RolloutSummary:
    """Step until ``episodes`` episodes have ended (each env's first one only, with ``first_only``).

    Statistics accumulate on the device; the host reads one counter per step to know when to stop.
    ``on_step(actions, reward, terminated, truncated, info)`` is called after every step (for logging).
    """
    n, device = env.num_envs, env.device
    if first_only:
        episodes = min(episodes, n)
    term_acc = torch.zeros(len(REWARD_TERMS), n, device=device)
    term_sum = torch.zeros(len(REWARD_TERMS), device=device)
    totals = torch.zeros(3, device=device)  # return, length, successes of counted episodes
    counted = torch.zeros((), dtype=torch.long, device=device)
    finished_once = torch.zeros(n, dtype=torch.bool, device=device)
    obs = env._observation()
    steps = 0
    terms = env._info["reward_terms"]
    while int(counted) < episodes:
        actions = policy(obs)
        obs, reward, terminated, truncated, info = env.step(actions)
        steps += n
        if on_step is not None:
            on_step(actions, reward, terminated, truncated, info)
        for j, name in enumerate(REWARD_TERMS):
            term_acc[j] += terms[name]
        done = terminated | truncated
        take = done & ~finished_once if first_only else done
        # Count at most the episodes still wanted, lowest env index first, so the sample does not depend on speed.
        room = episodes - counted
        take = take & (torch.cumsum(take.long(), 0) <= room)
        counted += take.sum()
        totals[0] += (info["episode_return"] * take).sum()
        totals[1] += (info["episode_length"].float() * take).sum()
        totals[2] += (info["episode_success"] & take).sum()
        term_sum += (term_acc * take).sum(1)
        term_acc *= ~done
        finished_once |= done
    count = max(int(counted), 1)
    t = (totals / count).tolist()
    return RolloutSummary(
        episodes=int(counted), success_rate=t[2], mean_return=t[0], mean_length=t[1],
        term_returns={name: float(v) / count for name, v in zip(REWARD_TERMS, term_sum.tolist())},
        env_steps=steps,
    )
