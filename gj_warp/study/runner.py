"""Running a study's steps, skipping what is done, within a time budget, so the study resumes where it stopped.

Each step writes ``<out>/<key>/done.json`` (atomically) when it has finished: what it measured, how long
it took, and the settings it ran with (its *fingerprint*). A later invocation skips a step whose marker
exists; if the marker's fingerprint differs from what the step would run now, the study stops with a
ConfigError instead of mixing results made with different settings.

Time budget (``max_minutes``): training runs get the time that is left and stop with a checkpoint (the
next invocation resumes them exactly); autoencoders and evaluations start only while their reserve is
left; ``report_reserve_s`` is kept for the figures and the report at the end.
"""

from __future__ import annotations

import datetime
import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

from gj_warp.errors import ConfigError
from gj_warp.results import atomic_write_text
from gj_warp.study.config import StudyConfig
from gj_warp.study.plan import Step, plan

MARKER = "done.json"
StepHandler = Callable[[Step, Path, float], "dict | None"]
"""(step, its folder, seconds left or inf) → what it measured, or None when the budget stopped it."""


@dataclass
class RunOutcome:
    """What one invocation did."""

    ran: list[str] = field(default_factory=list)
    """Keys of the steps that finished in this invocation."""
    skipped: list[str] = field(default_factory=list)
    """Keys of the steps already done before it."""
    stopped_at: str = ""
    """Key of the first step left undone because the budget ran out ('' when everything is done)."""
    seconds: float | None = None
    """Wall time of the steps of this invocation (None when it ran none: --report-only)."""

    @property
    def complete(self) -> bool:
        return not self.stopped_at


def marker_path(out: str | Path, key: str) -> Path:
    return Path(out) / key / MARKER


def read_marker(out: str | Path, key: str) -> dict | None:
    """The done marker of a step, or None when the step has not finished."""
    path = marker_path(out, key)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"the done marker {path} is not valid JSON ({err}); delete it to run the step again") from err


def write_marker(out: str | Path, step: Step, fingerprint: dict, result: dict, wall_s: float) -> None:
    """Mark a step done (temp file + rename: a marker is either whole or absent)."""
    marker = {"key": step.key, "step": asdict(step), "fingerprint": fingerprint, "wall_s": wall_s,
              "finished": datetime.datetime.now().isoformat(timespec="seconds"), "result": result}
    atomic_write_text(marker_path(out, step.key), json.dumps(marker, indent=1, default=_json_default) + "\n")


def _json_default(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} in a done marker")


def _normalised(value):
    """The fingerprint as JSON would give it back (tuples → lists), for comparing a marker with a step."""
    return json.loads(json.dumps(value, default=_json_default))


def run_steps(steps: list[Step], out: str | Path, handlers: Mapping[str, StepHandler],
              fingerprint: Callable[[Step], dict], deadline: float = math.inf,
              reserve_s: Callable[[Step], float] = lambda step: 0.0,
              log: Callable[[str], None] = print) -> RunOutcome:
    """Run every step not yet done, in order, until ``deadline`` (a time.monotonic() value)."""
    outcome = RunOutcome()
    for index, step in enumerate(steps):
        wanted = _normalised(fingerprint(step))
        marker = read_marker(out, step.key)
        if marker is not None:
            if marker.get("fingerprint") != wanted:
                raise ConfigError(
                    f"step {step.key} in {out} was done with other settings than this study's; use another --out, "
                    f"or delete {marker_path(out, step.key).parent} to redo it")
            outcome.skipped.append(step.key)
            continue
        left = deadline - time.monotonic()
        if left <= reserve_s(step):
            outcome.stopped_at = step.key
            log(f"[study] time budget used: stopping before {step.key} ({len(steps) - index} steps left); "
                "run the same command again to resume")
            return outcome
        log(f"[study] {index + 1}/{len(steps)} {step.key} ...")
        started = time.monotonic()
        step_dir = Path(out) / step.key
        step_dir.mkdir(parents=True, exist_ok=True)
        result = handlers[step.kind](step, step_dir, left)
        wall_s = time.monotonic() - started
        if result is None:
            outcome.stopped_at = step.key
            log(f"[study] time budget used during {step.key} after {wall_s:.1f} s (checkpointed); "
                "run the same command again to resume")
            return outcome
        write_marker(out, step, wanted, result, wall_s)
        outcome.ran.append(step.key)
        log(f"[study] {step.key} done in {wall_s:.1f} s")
    return outcome


def step_fingerprint(cfg: StudyConfig, step: Step) -> dict:
    """The settings a step's result depends on."""
    from gj_warp.study.training import learning_fields, sae_train_config, train_config

    if step.kind == "sae":
        data = asdict(sae_train_config(cfg, step.model))
        return {k: v for k, v in data.items() if k not in ("device", "output_dir", "checkpoint_path", "num_threads")}
    evaluation = {"episodes": cfg.eval_episodes, "num_envs": min(cfg.eval_num_envs, cfg.eval_episodes),
                  "seed": cfg.eval_seed, "log_envs": cfg.log_eval_envs}
    if step.kind == "baseline":
        return {"policy": step.policy, "num_humans": step.num_humans, "episode_steps": cfg.episode_steps,
                "reward_preset": cfg.reward_preset, **evaluation}
    fields = learning_fields(train_config(cfg, step))
    fields.pop("device", None)
    return {"train": fields, **(evaluation if step.kind == "evaluate" else {})}


def study_handlers(cfg: StudyConfig) -> dict[str, StepHandler]:
    """The function that runs each kind of step."""
    from gj_warp.study.evaluation import run_evaluation_step
    from gj_warp.study.training import run_sae_step, run_training_step

    return {
        "sae": lambda step, step_dir, left: run_sae_step(cfg, step),
        "train": lambda step, step_dir, left: run_training_step(cfg, step, left),
        "evaluate": lambda step, step_dir, left: run_evaluation_step(cfg, step, step_dir),
        "baseline": lambda step, step_dir, left: run_evaluation_step(cfg, step, step_dir),
    }


def step_reserve(cfg: StudyConfig, step: Step) -> float:
    """Seconds a step needs left to start (beyond the report's reserve)."""
    if step.kind == "sae":
        return 60.0 * cfg.sae_max_minutes
    if step.kind in ("evaluate", "baseline"):
        return cfg.eval_reserve_s
    return 0.0


def run_study(cfg: StudyConfig, command: str = "", log: Callable[[str], None] = print) -> RunOutcome:
    """Run (or resume) the study, then write its figures and RESULTS.md sections."""
    from gj_warp.study.report import write_report

    started = time.monotonic()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if command:
        atomic_write_text(out / "command.txt", command + "\n")
    outcome = RunOutcome()
    if not cfg.report_only:
        deadline = started + 60.0 * cfg.max_minutes - cfg.report_reserve_s if cfg.max_minutes else math.inf
        outcome = run_steps(plan(cfg), out, study_handlers(cfg), lambda step: step_fingerprint(cfg, step),
                            deadline, lambda step: step_reserve(cfg, step), log)
        outcome.seconds = time.monotonic() - started
    write_report(cfg, outcome, log=log)
    if cfg.report_only:
        log(f"[study] report regenerated from {out} in {time.monotonic() - started:.0f} s")
        return outcome
    log(f"[study] {len(outcome.ran)} steps run, {len(outcome.skipped)} already done"
        + (f", stopped before finishing {outcome.stopped_at}" if outcome.stopped_at else "")
        + f"; {time.monotonic() - started:.0f} s in this invocation")
    return outcome
