"""Evaluate any policy on the group-joining task: success, return and the social metrics of SPEC §9.

A policy is a callable ``policy(obs) -> actions`` (N, 2) on the env's device: a baseline of
gj_warp.policies, or a trained checkpoint (gj_warp.ppo.policy.load_policy). Recurrent policies also
have ``episode_ended(done)``, called after every step. evaluate_policy() and the functions after it build
the env and the policy themselves, from a PolicySource: a baseline by name, or a checkpoint given as
gj_warp.ppo.policy.CheckpointSource (this module imports nothing of gj_warp.ppo).

Env configs. A checkpoint is evaluated on its own training config (episode length, humans, reward preset,
observation mode), the baselines on the first checkpoint's (or on a config given), and ``overrides``
replace fields of either; each result keeps the config it ran on (``env_config``).

Sampling. Counting episodes as they finish would favour short ones (successes end early), so env i runs
exactly its first q_i episodes, q_i = E // N (+1 for the first E mod N envs): E episodes, from starts
that depend only on (seed, env index, episode index).

Metrics, per episode, then averaged over the episodes (states are those after each step; for the step
that ends an episode, the env's ``info["final_state"]``, i.e. before the auto-reset):
- success rate: fraction of episodes that reached |robot − C| < r_o (terminated).
- mean return: the summed reward of the episode (and the same per reward term).
- time to join: duration (steps · dt, seconds) of successful episodes only.
- path length: Σ_t |p_t − p_{t−1}| of the robot centre, metres.
- personal-space intrusion steps: steps after which the robot centre is within 1.2 m (δ_p) of any human centre.
- human displacement: Σ_t Σ_i |v_i| dt, metres walked by the humans.
- final gap balance (successful episodes only): how centred the robot ends in the gap it entered. With φ the
  angles around C, let ``ahead`` be the angle from the robot counter-clockwise to the nearest human and
  ``behind`` the angle clockwise back to the nearest human (ahead + behind = the gap's width); balance =
  1 − |ahead − behind| / (ahead + behind): 1 exactly on the gap's bisector (for K = 2 humans opposite each
  other: midway between them), 0 at a human's angle.
- relative performance (SPEC §9): 100·(R − R_random)/(R_vector − R_random), references on the same config.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import torch

from gj_warp.config import EnvConfig
from gj_warp.errors import ConfigError
from gj_warp.policies import check_baseline, make_policy

PERSONAL_SPACE_RADIUS = 1.2  # δ_p of SPEC §3
CHECK_EVERY = 16  # steps between host reads of "have all envs finished their episodes?"
# EnvConfig fields that shape what a policy observes (a checkpoint keeps its own wherever it is evaluated)
OBSERVATION_FIELDS = ("obs_mode", "camera_width", "camera_height", "camera_fov_deg", "camera_traversal")


def personal_space_intrusion(robot_pos: torch.Tensor, human_pos: torch.Tensor,
                             radius: float = PERSONAL_SPACE_RADIUS) -> torch.Tensor:
    """Whether the robot centre (N, 2) is within ``radius`` of any human centre (N, K, 2) → bool (N,)."""
    return ((human_pos - robot_pos[:, None, :]).norm(dim=-1) < radius).any(dim=1)


def human_displacement(human_vel: torch.Tensor, dt: float) -> torch.Tensor:
    """Distance the humans walk in one step, Σ_i |v_i| dt, from their velocities (N, K, 2) → (N,)."""
    return human_vel.norm(dim=-1).sum(dim=1) * dt


def gap_balance(robot_pos: torch.Tensor, human_pos: torch.Tensor, center: torch.Tensor) -> torch.Tensor:
    """1 − |ahead − behind| / (ahead + behind) of the robot's angle around C (see the module docstring):
    robot (N, 2), humans (N, K, 2), centre (N, 2) → (N,) in [0, 1]."""
    two_pi = 2.0 * math.pi
    robot = robot_pos - center
    humans = human_pos - center[:, None, :]
    robot_angle = torch.atan2(robot[:, 1], robot[:, 0])[:, None]
    human_angle = torch.atan2(humans[..., 1], humans[..., 0])
    # counter-clockwise angle from the robot to each human, in [0, 2π); the clockwise one is 2π minus it,
    # so a robot exactly at a human's angle has ahead = 0 and a full gap behind: balance 0
    ccw = torch.remainder(human_angle - robot_angle, two_pi)
    ahead = ccw.min(dim=1).values
    behind = (two_pi - ccw).min(dim=1).values
    return 1.0 - (ahead - behind).abs() / (ahead + behind).clamp(min=1e-12)


def relative_performance(mean_return: float, random_return: float, vector_return: float) -> float:
    """100·(R − R_random)/(R_vector − R_random) (SPEC §9); NaN when the references coincide."""
    span = vector_return - random_return
    return 100.0 * (mean_return - random_return) / span if span != 0 else math.nan


@dataclass
class EvaluationResult:
    """Means over the evaluated episodes (see the module docstring for each definition)."""

    policy: str
    episodes: int
    success_rate: float
    mean_return: float
    mean_length: float
    time_to_join_s: float
    path_length_m: float
    intrusion_steps: float
    human_displacement_m: float
    gap_balance: float
    term_returns: dict[str, float] = field(default_factory=dict)
    env_steps: int = 0
    wall_s: float = 0.0
    relative_performance: float = math.nan
    env_config: EnvConfig | None = field(default=None, repr=False, compare=False)
    """The env config evaluated on (set by evaluate_policy; not part of row())."""

    def row(self) -> dict:
        """A flat dict for tables (reward terms as term/<name>)."""
        data = asdict(self)
        data.pop("env_config")
        terms = data.pop("term_returns")
        return {**data, **{f"term/{k}": v for k, v in terms.items()}}


def evaluate(env, policy, episodes: int, seed: int = 12345, name: str = "") -> EvaluationResult:
    """Reset ``env`` with ``seed`` and run ``episodes`` episodes of ``policy``; means of every metric."""
    check_episodes(episodes)
    n, device, dt = env.num_envs, env.device, env.config.dt
    quota = torch.full((n,), episodes // n, device=device) + (torch.arange(n, device=device) < episodes % n)
    completed = torch.zeros(n, dtype=torch.long, device=device)
    # per env, the episode in progress: path, intrusion steps, displacement, reward terms
    running = torch.zeros(n, 3, device=device)
    # counted episodes: count, return, successes, length, length of successes, path, intrusions, displacement, gap
    totals = torch.zeros(9, device=device, dtype=torch.float64)
    term_names: tuple[str, ...] = ()
    running_terms = term_totals = None

    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    previous_pos = env.state.robot_pos.clone()
    max_steps = int(quota.max()) * env.config.episode_steps
    steps = 0
    for steps in range(1, max_steps + 1):
        actions = policy(obs)
        obs, reward, terminated, truncated, info = env.step(actions)
        done = terminated | truncated
        if hasattr(policy, "episode_ended"):
            policy.episode_ended(done)
        final, state = info["final_state"], env.state
        robot = torch.where(done[:, None], final["robot_pos"], state.robot_pos)
        humans = torch.where(done[:, None, None], final["human_pos"], state.human_pos)
        human_vel = torch.where(done[:, None, None], final["human_vel"], state.human_vel)
        running[:, 0] += (robot - previous_pos).norm(dim=1)
        running[:, 1] += personal_space_intrusion(robot, humans).float()
        running[:, 2] += human_displacement(human_vel, dt)
        previous_pos.copy_(state.robot_pos)  # after the auto-reset: where the next step starts from

        terms = info.get("reward_terms") or {}
        if running_terms is None:
            term_names = tuple(terms)
            running_terms = torch.zeros(n, len(terms), device=device)
            term_totals = torch.zeros(len(terms), device=device, dtype=torch.float64)
        if terms:
            running_terms += torch.stack([terms[k] for k in term_names], dim=1)

        counted = (done & (completed < quota)).float()
        success = info["episode_success"].float()
        length = info["episode_length"].float()
        balance = torch.nan_to_num(gap_balance(final["robot_pos"], final["human_pos"], final["center"]))
        per_env = torch.stack([torch.ones_like(length), info["episode_return"].float(), success, length,
                               length * success, running[:, 0], running[:, 1], running[:, 2], balance * success], 1)
        totals += (counted @ per_env).double()
        if terms:
            term_totals += (counted @ running_terms).double()
            running_terms *= (~done).float()[:, None]
        running *= (~done).float()[:, None]
        completed += done.long()
        if steps % CHECK_EVERY == 0 and bool((completed >= quota).all()):
            break

    count, ret, succ, length, succ_length, path, intrusions, displacement, balance = totals.tolist()
    if count < episodes:
        raise ConfigError(f"only {int(count)} of {episodes} episodes ended within {max_steps} steps; "
                          "is episode_steps the env's limit?")
    per_success = (lambda v: v / succ) if succ else (lambda v: math.nan)
    return EvaluationResult(
        policy=name or getattr(policy, "name", "") or type(policy).__name__, episodes=int(count),
        success_rate=succ / count, mean_return=ret / count, mean_length=length / count,
        time_to_join_s=per_success(succ_length) * dt, path_length_m=path / count, intrusion_steps=intrusions / count,
        human_displacement_m=displacement / count, gap_balance=per_success(balance),
        term_returns={k: v / count for k, v in zip(term_names, term_totals.tolist())} if term_totals is not None else {},
        env_steps=steps * n, wall_s=time.perf_counter() - start,
    )


class PolicySource(Protocol):
    """What evaluation needs of a policy it builds itself: a name, the env config it was trained on (None for
    a baseline, which runs on any) and the policy acting on a given env. gj_warp.ppo.policy.CheckpointSource
    is the one for trained checkpoints; this module knows no checkpoints (the dependency runs from ppo to here)."""

    name: str
    env_config: EnvConfig | None

    def make(self, env):
        ...


@dataclass(frozen=True)
class Baseline:
    """A baseline of gj_warp.policies by name: 'random', 'sfm', 'straight' or 'straight@V'."""

    name: str
    env_config: None = None

    def __post_init__(self) -> None:
        check_baseline(self.name)

    def make(self, env):
        return make_policy(self.name, env)


def as_source(policy: str | PolicySource) -> PolicySource:
    """A PolicySource as it is, a string as a Baseline (checkpoints come as gj_warp.ppo.policy.CheckpointSource)."""
    return Baseline(policy) if isinstance(policy, str) else policy


MAX_EPISODES = 1_000_000
"""Evaluation episodes per policy at most: a bound on time (before, --episodes 1000000000000 was accepted)."""


def check_episodes(episodes, name: str = "episodes") -> None:
    """The number of evaluation episodes must be an int in [1, MAX_EPISODES]."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= MAX_EPISODES:
        raise ConfigError(f"{name} = {episodes!r} is out of range; allowed: an int in [1, {MAX_EPISODES}]")


def baseline_config(policies: Sequence[str | PolicySource], config: EnvConfig | None = None) -> EnvConfig:
    """The env config the baselines run on: ``config`` when given, else the first checkpoint's training
    config, else EnvConfig's defaults; in vector mode, since the baselines observe nothing (they read env.state)."""
    if config is None:
        trained = [source.env_config for source in map(as_source, policies) if source.env_config is not None]
        config = trained[0] if trained else EnvConfig()
    return config.replace(obs_mode="vector")


def policy_config(policy: PolicySource, baselines: EnvConfig, overrides: Mapping[str, Any] | None = None) -> EnvConfig:
    """The env config ``policy`` is evaluated on: a checkpoint's own training config, a baseline's
    ``baselines``; ``overrides`` (EnvConfig fields) replace either's."""
    own = policy.env_config if policy.env_config is not None else baselines
    return own.replace(**(overrides or {}))


def on_task_of(policy: PolicySource, config: EnvConfig) -> EnvConfig:
    """``config``'s task (episodes, humans, reward) as ``policy`` observes it: with a checkpoint's own
    observation settings, or in vector mode for a baseline. Where the relative-performance references run."""
    if policy.env_config is None:
        return config.replace(obs_mode="vector")
    return config.replace(**{name: getattr(policy.env_config, name) for name in OBSERVATION_FIELDS})


def evaluate_policy(policy: str | PolicySource, config: EnvConfig, episodes: int, device: str = "cpu",
                    seed: int = 12345, num_envs: int = 0, demo: bool = False) -> EvaluationResult:
    """Evaluate a policy on a fresh env of ``config``: ``episodes`` random episodes on ``num_envs`` envs (default:
    one episode per env, at most 1000 envs), or with ``demo`` each of the 8 demo starts once."""
    from gj_warp.env import GroupJoinEnv

    policy = as_source(policy)
    check_episodes(episodes)
    if demo:
        config, episodes = config.replace(spawn="demo", num_envs=8), 8
    else:
        config = config.replace(spawn="random", num_envs=num_envs or min(episodes, 1000))
    env = GroupJoinEnv(config, device=device)
    try:
        result = evaluate(env, policy.make(env), episodes, seed=seed, name=policy.name)
    finally:
        env.close()
    result.env_config = config
    return result


def evaluate_policies(policies: Sequence[str | PolicySource], config: EnvConfig | None = None, episodes: int = 1000,
                      device: str = "cpu", seed: int = 12345, num_envs: int = 0, demo: bool = False,
                      overrides: Mapping[str, Any] | None = None) -> list[EvaluationResult]:
    """Each policy on its own env config (policy_config: a checkpoint's training config, the baselines
    ``config`` or baseline_config's choice, ``overrides`` on top), one result per policy, in order."""
    check_episodes(episodes)
    sources = [as_source(policy) for policy in policies]
    baselines = baseline_config(sources, config)
    return [evaluate_policy(source, policy_config(source, baselines, overrides), episodes, device, seed, num_envs, demo)
            for source in sources]


def evaluate_suite(policies: Sequence[str | PolicySource], config: EnvConfig | None = None, episodes: int = 1000,
                   device: str = "cpu", seed: int = 12345, num_envs: int = 0,
                   vector_reference: PolicySource | None = None,
                   overrides: Mapping[str, Any] | None = None) -> dict[str, list[EvaluationResult]]:
    """Every policy on ``episodes`` random episodes and on the 8 demo starts, each on its env config as in
    evaluate_policies, with relative performance against ``random`` and the ``vector_reference`` checkpoint,
    both measured on each result's own task and seeds. Returns {"random episodes": [...], "demo starts": [...]}."""
    sources = [as_source(policy) for policy in policies]
    out = {}
    for label, demo in (("random episodes", False), ("demo starts", True)):
        results = evaluate_policies(sources, config, episodes, device, seed, num_envs, demo, overrides)
        measured = {(source.name, result.env_config): result for source, result in zip(sources, results)}

        def reference_return(source: PolicySource, result: EvaluationResult) -> float:
            task = on_task_of(source, result.env_config)
            if (source.name, task) not in measured:
                measured[source.name, task] = evaluate_policy(source, task, episodes, device, seed, num_envs, demo)
            return measured[source.name, task].mean_return

        if vector_reference is not None:
            for result in results:
                result.relative_performance = relative_performance(
                    result.mean_return, reference_return(Baseline("random"), result),
                    reference_return(vector_reference, result))
        out[label] = results
    return out


def describe_task(config: EnvConfig) -> str:
    """The fields of an env config that decide what is measured, for a table's header."""
    return (f"episode_steps={config.episode_steps} ({config.episode_steps * config.dt:.3g} s), "
            f"num_humans={config.num_humans}, reward_preset={config.reward_preset!r}, obs_mode={config.obs_mode!r}"
            + (f", obs_frame={config.obs_frame!r}" if config.obs_mode == "vector" else ""))


def describe_configs(results: Sequence[EvaluationResult]) -> str:
    """Which env config each result ran on: one description when they share it, else per group of policies."""
    groups: dict[str, list[str]] = {}
    for result in results:
        groups.setdefault(describe_task(result.env_config), []).append(result.policy)
    if len(groups) == 1:
        return next(iter(groups))
    return "; ".join(f"{', '.join(names)}: {task}" for task, names in groups.items())


SUMMARY_COLUMNS = ("policy", "episodes", "success_rate", "mean_return", "relative_performance", "time_to_join_s",
                   "path_length_m", "intrusion_steps", "human_displacement_m", "gap_balance")


def results_table(results: Sequence[EvaluationResult], columns: Sequence[str] = SUMMARY_COLUMNS) -> str:
    """A markdown table of the summary metrics (or ``columns``), one row per policy."""
    from gj_warp.results import markdown_table

    rows = []
    for result in results:
        row = {k: v for k, v in result.row().items() if k in columns}
        rows.append({k: ("n/a" if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})
    return markdown_table(rows, list(columns))
