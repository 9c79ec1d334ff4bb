"""Evaluate any policy on the group-joining task: success, return and the social metrics of SPEC §9.

A policy is a callable ``policy(obs) -> actions`` (N, 2) on the env's device: a baseline of
gj_warp.policies, or a trained checkpoint (gj_warp.ppo.policy.load_policy). Recurrent policies also
have ``episode_ended(done)``, called after every step.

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
from dataclasses import asdict, dataclass, field

import torch

from gj_warp.config import EnvConfig
from gj_warp.errors import ConfigError

PERSONAL_SPACE_RADIUS = 1.2  # δ_p of SPEC §3
CHECK_EVERY = 16  # steps between host reads of "have all envs finished their episodes?"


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

    def row(self) -> dict:
        """A flat dict for tables (reward terms as term/<name>)."""
        data = asdict(self)
        terms = data.pop("term_returns")
        return {**data, **{f"term/{k}": v for k, v in terms.items()}}


def evaluate(env, policy, episodes: int, seed: int = 12345, name: str = "") -> EvaluationResult:
    """Reset ``env`` with ``seed`` and run ``episodes`` episodes of ``policy``; means of every metric."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"episodes = {episodes!r} is out of range; allowed: an int >= 1")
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


class StraightAtSpeed:
    """'straight@V': track V m/s straight at C (the sfm's proportional controller): the pace/success trade-off
    of the reward, one speed at a time."""

    def __init__(self, env, speed: float, gain: float = 10.0):
        if not 0.0 < speed <= 5.0:
            raise ConfigError(f"straight@ speed = {speed!r} is out of range; allowed: (0, 5] m/s")
        self.env, self.speed, self.gain, self.name = env, speed, gain, f"straight@{speed:g}"

    def __call__(self, obs=None) -> torch.Tensor:
        from gj_warp.policies import track_velocity

        return track_velocity(self.env, self.speed * self.env.state.robot_forward, self.gain)


def is_baseline(spec: str) -> bool:
    """Whether ``spec`` names a baseline rather than a checkpoint."""
    from gj_warp.policies import BASELINES

    return spec in BASELINES or spec.startswith("straight@")


def make_eval_policy(spec: str, env):
    """A baseline by name ('random', 'sfm', 'straight', or 'straight@V' for V m/s straight at C) or a trained
    checkpoint (a file or run directory)."""
    from gj_warp.policies import BASELINES, make_policy

    if spec in BASELINES:
        policy = make_policy(spec, env)
        policy.name = spec
        return policy
    if spec.startswith("straight@"):
        try:
            speed = float(spec.split("@", 1)[1])
        except ValueError:
            raise ConfigError(f"policy {spec!r}: expected 'straight@<speed in m/s>', e.g. 'straight@2'") from None
        return StraightAtSpeed(env, speed)
    from gj_warp.ppo.policy import load_policy

    return load_policy(spec, env)


def evaluate_spec(spec: str, config: EnvConfig, episodes: int, device: str = "cpu", seed: int = 12345,
                  num_envs: int = 0, demo: bool = False) -> EvaluationResult:
    """Evaluate a baseline or checkpoint on a fresh env of ``config`` (its obs_mode is taken from a
    checkpoint): ``episodes`` random episodes on ``num_envs`` envs (default: one episode per env, at most
    1000 envs), or with ``demo`` each of the 8 demo starts once."""
    from gj_warp.env import GroupJoinEnv

    if not is_baseline(spec):
        from gj_warp.ppo.checkpoint import load_checkpoint

        trained = load_checkpoint(spec)["config"].env
        config = config.replace(obs_mode=trained.obs_mode, num_humans=trained.num_humans)
    if demo:
        config, episodes = config.replace(spawn="demo", num_envs=8), 8
    else:
        config = config.replace(spawn="random", num_envs=num_envs or min(episodes, 1000))
    env = GroupJoinEnv(config, device=device)
    try:
        return evaluate(env, make_eval_policy(spec, env), episodes, seed=seed, name=spec)
    finally:
        env.close()


def evaluate_suite(specs: list[str], config: EnvConfig, episodes: int = 1000, device: str = "cpu",
                   seed: int = 12345, num_envs: int = 0, vector_reference: str = "") -> dict[str, list[EvaluationResult]]:
    """Every policy of ``specs`` on ``episodes`` random episodes and on the 8 demo starts, with relative
    performance against ``random`` and the ``vector_reference`` checkpoint, both measured here on the same
    config and seeds. Returns {"random episodes": [...], "demo starts": [...]}, one result per spec."""
    out = {}
    for label, demo in (("random episodes", False), ("demo starts", True)):
        results = {spec: evaluate_spec(spec, config, episodes, device, seed, num_envs, demo) for spec in specs}
        random_result = results.get("random") or evaluate_spec("random", config, episodes, device, seed, num_envs, demo)
        reference = None
        if vector_reference:
            reference = results.get(vector_reference) or evaluate_spec(vector_reference, config, episodes, device,
                                                                        seed, num_envs, demo)
        for result in results.values():
            if reference is not None:
                result.relative_performance = relative_performance(result.mean_return, random_result.mean_return,
                                                                   reference.mean_return)
        out[label] = list(results.values())
    return out


SUMMARY_COLUMNS = ("policy", "episodes", "success_rate", "mean_return", "relative_performance", "time_to_join_s",
                   "path_length_m", "intrusion_steps", "human_displacement_m", "gap_balance")


def results_table(results: list[EvaluationResult]) -> str:
    """A markdown table of the summary metrics, one row per policy."""
    from gj_warp.results import markdown_table

    rows = []
    for result in results:
        row = {k: v for k, v in result.row().items() if k in SUMMARY_COLUMNS}
        rows.append({k: ("n/a" if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})
    return markdown_table(rows, list(SUMMARY_COLUMNS))
