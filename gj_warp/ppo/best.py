"""The best checkpoint so far: the policy that, acting deterministically, joined the group most often.

Why: under the v0.2a reward a slow member-like approach earns more than it costs (+0.0016 a step), so from
far starts the return-maximising pace is a crawl, and a policy that has learned to join can drift towards
lingering late in training while its return keeps rising (RESULTS.md eval-gpu, eval-cpu-vector-ff-*). The
last checkpoint is then not the best one at the task. Every ``best_every`` iterations, and at the end, the
trainer runs the current policy as evaluation does (the Gaussian's mean, frozen normaliser) for one episode
in each env of a separate env with fixed starts (seed ``best_seed``, not the evaluation's), and writes
``best.pt`` when the success rate is higher than before, ties going to the higher mean return.
The training episodes are no guide to this: early in training the action noise itself reaches the group
(choosing by the last 256+ training episodes instead, a CPU vector-ff run's pick, whose 261 training
episodes had joined in 96 %, joined in 40 % of 1000 evaluation episodes with its mean actions; RESULTS.md
eval-cpu-vector-ff-best-window. Chosen as here: 96.4 %, eval-cpu-vector-ff-best).
"""

from __future__ import annotations

import math

import torch

BEST_NAME = "best.pt"
CHECK_EVERY_STEPS = 50  # steps between two looks (host reads) at whether every env has finished


def greedy_score(env, policy, seed: int, max_steps: int) -> tuple[float, float]:
    """Success rate and mean return of the first episode of every env of ``env`` under ``policy``
    (a gj_warp.ppo.policy.LearnedPolicy), started by ``env.reset(seed=seed)``; every episode ends within
    ``max_steps`` (the episode limit)."""
    obs, _ = env.reset(seed=seed)
    n = env.num_envs
    finished = torch.zeros(n, dtype=torch.bool, device=env.device)
    success = torch.zeros(n, device=env.device)
    returns = torch.zeros(n, device=env.device)
    for step in range(1, max_steps + 1):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        done = terminated | truncated
        policy.episode_ended(done)
        first = done & ~finished
        success = torch.where(first, info["episode_success"].float(), success)
        returns = torch.where(first, info["episode_return"].float(), returns)
        finished |= done
        if step % CHECK_EVERY_STEPS == 0 and bool(finished.all()):
            break
    return float(success.mean()), float(returns.mean())


def greedy_scorer(env, net, seed: int):
    """``score(agent, normalizer) -> (success rate, mean return)``: greedy_score of the agent's current policy on
    ``env`` (its observations through the frozen encoder of ``net`` when it has a camera), for its whole episode
    limit; the agent is left in training mode."""
    from gj_warp.ppo.observations import make_observation_transform
    from gj_warp.ppo.policy import LearnedPolicy

    transform = make_observation_transform(env, net)
    steps = env.config.episode_steps if hasattr(env, "config") else env.episode_steps

    def score(agent, normalizer) -> tuple[float, float]:
        result = greedy_score(env, LearnedPolicy(agent, normalizer, transform, env.num_envs, env.device), seed, steps)
        agent.train()
        return result

    return score


class BestTracker:
    """The best (success rate, mean return) seen at the trainer's evaluations, and where."""

    def __init__(self):
        self.success_rate = -math.inf
        self.return_mean = -math.inf
        self.iteration = 0
        self.global_step = 0

    def update(self, iteration: int, global_step: int, success_rate: float, return_mean: float) -> bool:
        """Record one evaluation; True when it beats the best so far (then best.pt should be written)."""
        if (success_rate, return_mean) <= (self.success_rate, self.return_mean):
            return False
        self.success_rate, self.return_mean = success_rate, return_mean
        self.iteration, self.global_step = iteration, global_step
        return True

    def state_dict(self) -> dict:
        """Where best.pt was taken and its evaluation's numbers (also what a resumed run continues from)."""
        return {"iteration": self.iteration, "global_step": self.global_step, "success_rate": self.success_rate,
                "return_mean": self.return_mean}

    def load_state_dict(self, state: dict) -> None:
        self.success_rate, self.return_mean = state["success_rate"], state["return_mean"]
        self.iteration, self.global_step = state["iteration"], state["global_step"]
