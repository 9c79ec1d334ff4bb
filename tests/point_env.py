"""A tiny batched environment with GroupJoinEnv's contract, for testing the trainer without the simulator.

A point in the plane starts at a random position in [−1, 1]² and must reach the origin (|p| < goal_radius:
+1 and ``terminated``); every step costs ``step_cost`` and pays the distance gained; episodes are
``truncated`` after ``episode_steps``. Auto-reset happens in the same step, with ``info["final_obs"]``
holding the true last observation, exactly as GroupJoinEnv does. PPO solves it in a few seconds on a CPU.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from gj_warp.seeding import check_seed, fold_seed


class PointGoalEnv:
    """N point robots that each must reach the origin; torch tensors in and out on ``device``."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
    obs_dim = 4

    def __init__(self, num_envs: int = 16, device: str | torch.device = "cpu", episode_steps: int = 50,
                 goal_radius: float = 0.1, step_cost: float = 0.01, nan_after_steps: int = 0):
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.episode_steps = episode_steps
        self.goal_radius = goal_radius
        self.step_cost = step_cost
        # Test hook for the trainer's NaN guard: the observation turns NaN after this many steps (0 = never).
        self.nan_after_steps = nan_after_steps
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        n, dev = num_envs, self.device
        self.pos = torch.zeros(n, 2, device=dev)
        self.vel = torch.zeros(n, 2, device=dev)
        self.step_count = torch.zeros(n, dtype=torch.int32, device=dev)
        self.episode_return = torch.zeros(n, device=dev)
        self.total_steps = 0
        self.generator = torch.Generator(device=dev)
        self._obs = torch.zeros(n, self.obs_dim, device=dev)
        self._final_obs = torch.zeros(n, self.obs_dim, device=dev)

    def _observe(self, out: torch.Tensor) -> torch.Tensor:
        torch.cat([-self.pos, self.vel], dim=1, out=out)
        if self.nan_after_steps and self.total_steps >= self.nan_after_steps:
            out.fill_(float("nan"))
        return out

    def _respawn(self, mask: torch.Tensor) -> None:
        fresh = torch.rand(self.num_envs, 2, generator=self.generator, device=self.device) * 2.0 - 1.0
        keep = ~mask[:, None]
        self.pos = torch.where(keep, self.pos, fresh)
        self.vel = torch.where(keep, self.vel, torch.zeros_like(self.vel))
        self.step_count = torch.where(mask, torch.zeros_like(self.step_count), self.step_count)
        self.episode_return = torch.where(mask, torch.zeros_like(self.episode_return), self.episode_return)

    def reset(self, seed: int | None = None):
        """Respawn every env; returns (obs (N, 4), info)."""
        if seed is not None:
            self.generator.manual_seed(fold_seed(check_seed(seed), 64))  # any non-negative int
        self._respawn(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        return self._observe(self._obs), {}

    def step(self, actions: torch.Tensor):
        """Apply (N, 2) actions in [−1, 1]; returns (obs, reward, terminated, truncated, info)."""
        actions = actions.clamp(-1.0, 1.0)
        distance_before = self.pos.norm(dim=1)
        self.vel = 0.8 * self.vel + 0.05 * actions
        self.pos = self.pos + self.vel
        self.step_count += 1
        self.total_steps += 1
        distance = self.pos.norm(dim=1)
        terminated = distance < self.goal_radius
        truncated = (self.step_count >= self.episode_steps) & ~terminated
        terms = {
            "progress": distance_before - distance,
            "step_cost": torch.full_like(distance, -self.step_cost),
            "success": terminated.float(),
        }
        reward = terms["progress"] + terms["step_cost"] + terms["success"]
        self.episode_return += reward
        done = terminated | truncated
        info = {
            "final_obs": self._observe(self._final_obs),
            "reward_terms": terms,
            "episode_return": self.episode_return.clone(),
            "episode_length": self.step_count.clone(),
            "episode_success": terminated.clone(),
        }
        self._respawn(done)
        return self._observe(self._obs), reward, terminated, truncated, info

    def steps_to_truncation(self) -> torch.Tensor:
        """(N,) steps until each env's episode reaches episode_steps unless it reaches the goal first."""
        return self.episode_steps - self.step_count

    def state_dict(self) -> dict:
        """Everything that decides the env's future: positions, counters and the random generator."""
        return {"pos": self.pos.clone(), "vel": self.vel.clone(), "step_count": self.step_count.clone(),
                "episode_return": self.episode_return.clone(), "total_steps": self.total_steps,
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        """Restore a state_dict(); the next step continues exactly as the saved env would have."""
        self.pos, self.vel = state["pos"].to(self.device), state["vel"].to(self.device)
        self.step_count = state["step_count"].to(self.device)
        self.episode_return = state["episode_return"].to(self.device)
        self.total_steps = state["total_steps"]
        self.generator.set_state(state["generator"])
        self._observe(self._obs)
