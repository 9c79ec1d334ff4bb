"""The study's evaluation steps: gj_warp.evaluation's metrics, with the evaluated episodes logged to MCAP.

Every policy (a trained run or a baseline) is evaluated twice, as in gj_warp.evaluation.evaluate_suite:
on ``eval_episodes`` random episodes and on the 8 demo starts. gj_warp.evaluation.evaluate() steps the
env itself, so the logging rides on a thin wrapper of the env (``RecordedEnv``) whose reset() starts an
EpisodeRecorder and whose step() hands it every step. The demo log (all 8 envs) is what the trajectory
figure and the side-by-side video are drawn from; of the random episodes the first ``log_eval_envs``
envs are logged. Trained runs are evaluated on their own training env config (observation mode, number
of humans, image size), with a fresh batch size and spawn.
"""

from __future__ import annotations

from pathlib import Path

from gj_warp.config import EnvConfig
from gj_warp.evaluation import evaluate
from gj_warp.ppo.best import BEST_NAME
from gj_warp.ppo.policy import policy_source
from gj_warp.study.config import StudyConfig
from gj_warp.study.plan import Step
from gj_warp.study.training import train_config

RANDOM_LOG = "random_episodes.mcap"
DEMO_LOG = "demo_starts.mcap"
DEMO_STARTS = 8


class RecordedEnv:
    """``env`` with an EpisodeRecorder fed by every reset() and step(); everything else is the env's own."""

    def __init__(self, env, recorder):
        self._env, self._recorder = env, recorder

    def reset(self, *args, **kwargs):
        out = self._env.reset(*args, **kwargs)
        self._recorder.start()
        return out

    def step(self, actions):
        obs, reward, terminated, truncated, info = self._env.step(actions)
        self._recorder.record_step(actions, reward, terminated, truncated, info)
        return obs, reward, terminated, truncated, info

    def __getattr__(self, name):
        return getattr(self._env, name)


def eval_env_config(cfg: StudyConfig, step: Step) -> EnvConfig:
    """The env config a step's policy is evaluated on (before the batch size and spawn are set)."""
    if step.kind == "baseline":
        return EnvConfig(num_humans=step.num_humans, **cfg.task_env(step.task))
    return train_config(cfg, step).env


def evaluate_logged(config: EnvConfig, spec: str, episodes: int, device: str, seed: int, log_path: Path,
                    log_envs: int, name: str, metadata: dict):
    """evaluate() of policy ``spec`` on a fresh env of ``config``, the first ``log_envs`` envs logged to MCAP."""
    from gj_warp.env import GroupJoinEnv
    from gj_warp.episodes import EpisodeRecorder

    env = GroupJoinEnv(config, device=device)
    try:
        policy = policy_source(spec).make(env)
        if not log_envs:
            return evaluate(env, policy, episodes, seed=seed, name=name)
        with EpisodeRecorder(log_path, env, env_ids=list(range(log_envs)), metadata=metadata) as recorder:
            return evaluate(RecordedEnv(env, recorder), policy, episodes, seed=seed, name=name)
    finally:
        env.close()


def run_evaluation_step(cfg: StudyConfig, step: Step, step_dir: Path) -> dict:
    """Evaluate a trained run or a baseline on random episodes and on the demo starts; rows of both."""
    if step.kind == "baseline":
        spec, name = step.policy, step.policy
    else:
        spec, name = train_config(cfg, step).out, step.config
        if cfg.evaluate_checkpoint == "best" and (Path(spec) / BEST_NAME).is_file():
            spec = str(Path(spec) / BEST_NAME)
    config = eval_env_config(cfg, step)
    metadata = {"source": "scripts/study.py", "step": step.key, "policy": name, "seed": step.seed,
                "checkpoint": Path(spec).name if step.kind != "baseline" else ""}
    random_config = config.replace(spawn="random", num_envs=min(cfg.eval_num_envs, cfg.eval_episodes))
    random_result = evaluate_logged(random_config, spec, cfg.eval_episodes, cfg.device, cfg.eval_seed,
                                    step_dir / RANDOM_LOG, min(cfg.log_eval_envs, random_config.num_envs), name,
                                    {**metadata, "episodes": "random"})
    demo_config = config.replace(spawn="demo", num_envs=DEMO_STARTS)
    demo_result = evaluate_logged(demo_config, spec, DEMO_STARTS, cfg.device, cfg.eval_seed, step_dir / DEMO_LOG,
                                  DEMO_STARTS, name, {**metadata, "episodes": "demo starts"})
    return {"random": random_result.row(), "demo": demo_result.row(), "checkpoint": metadata["checkpoint"]}
