"""Running a study's steps, skipping what is done, within a time budget, so the study resumes where it stopped.

Each step writes ``<out>/<key>/done.json`` (atomically) when it has finished: what it measured, how long
it took, and the settings it ran with (its *fingerprint*). A later invocation skips a step whose marker
exists; if a setting of the marker's fingerprint differs from what the step would run now, the study stops
with a ConfigError instead of mixing results made with different settings (settings only one side knows,
fields added to the code since, are not compared).

Time budget (``max_minutes``): training runs get the time that is left and stop with a checkpoint (the
next invocation resumes them exactly); autoencoders and evaluations start only while their reserve is
left; ``report_reserve_s`` is kept for the figures and the report at the end.
"""

from __future__ import annotations

import contextlib
import datetime
import functools
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path

from gj_warp.errors import ConfigError
from gj_warp.results import atomic_write_text
from gj_warp.study.config import StudyConfig
from gj_warp.study.markers import INVOCATIONS, json_default, marker_path, read_marker, write_marker
from gj_warp.study.plan import Step, plan, prerequisites

StepRunner = Callable[[Step, Path, float], "dict | None"]
"""(step, its folder, the deadline) → what it measured, or None when the budget stopped it."""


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


def _normalised(value):
    """The fingerprint as JSON would give it back (tuples → lists), for comparing a marker with a step."""
    return json.loads(json.dumps(value, default=json_default))


def _agree(saved, wanted) -> bool:
    """Whether the settings both fingerprints name are equal. A setting only one of them names is a field
    added to (or removed from) the code since the marker was written, at its default: it changed nothing."""
    if isinstance(saved, dict) and isinstance(wanted, dict):
        return all(_agree(saved[k], wanted[k]) for k in saved.keys() & wanted.keys())
    return saved == wanted


def _check_done(out: str | Path, step: Step, wanted: dict) -> bool:
    """Whether ``step`` is done; ConfigError when its marker was made with other settings."""
    marker = read_marker(out, step.key)
    if marker is None:
        return False
    if not _agree(marker.get("fingerprint"), wanted):
        raise ConfigError(
            f"step {step.key} in {out} was done with other settings than this study's; use another --out, "
            f"or delete {marker_path(out, step.key).parent} to redo it")
    return True


def _inline(run_step: StepRunner, *args) -> Future:
    """Run now, in this process, and hand the outcome back as a finished Future (workers = 1)."""
    future: Future = Future()
    try:
        future.set_result(run_step(*args))
    except BaseException as err:  # noqa: BLE001  (re-raised by the scheduler, in order)
        future.set_exception(err)
    return future


def run_steps(steps: list[Step], out: str | Path, run_step: StepRunner, fingerprint: Callable[[Step], dict],
              deadline: float = math.inf, reserve_s: Callable[[Step], float] = lambda step: 0.0,
              log: Callable[[str], None] = print, executor: Executor | None = None, workers: int = 1,
              prerequisites: Callable[[Step], tuple[str, ...]] = lambda step: ()) -> RunOutcome:
    """Run every step not yet done until ``deadline`` (a time.monotonic() value, the same in every process).

    Steps start in plan order once their prerequisites are done: one at a time in this process, or up to
    ``workers`` at once on ``executor`` (a process pool on a GPU). A step the budget stopped stays unmarked,
    and so do the steps that need it; the first failure stops new starts and is raised once the running
    steps have ended (their results are kept)."""
    outcome = RunOutcome()
    pending = []
    for step in steps:
        wanted = _normalised(fingerprint(step))
        if _check_done(out, step, wanted):
            outcome.skipped.append(step.key)
        else:
            pending.append((step, wanted))
    done = set(outcome.skipped)
    running: dict[Future, tuple[Step, dict, float]] = {}
    failure: BaseException | None = None
    out_of_budget = False
    while True:
        while not out_of_budget and failure is None and len(running) < (workers if executor else 1):
            ready = next((p for p in pending if all(k in done for k in prerequisites(p[0]))), None)
            if ready is None:
                break
            step, wanted = ready
            if deadline - time.monotonic() <= reserve_s(step):
                out_of_budget = True
                log(f"[study] time budget used: no new step after {len(done)} of {len(steps)}; "
                    "run the same command again to resume")
                break
            pending.remove(ready)
            step_dir = Path(out) / step.key
            step_dir.mkdir(parents=True, exist_ok=True)
            log(f"[study] {steps.index(step) + 1}/{len(steps)} {step.key} ...")
            started = time.monotonic()
            args = (step, step_dir, deadline)
            future = executor.submit(run_step, *args) if executor else _inline(run_step, *args)
            running[future] = (step, wanted, started)
            if executor is None:
                break  # inline: handle this step's end before choosing the next
        if not running:
            break
        finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
        for future in sorted(finished, key=lambda f: steps.index(running[f][0])):
            step, wanted, started = running.pop(future)
            wall_s = time.monotonic() - started
            if future.exception() is not None:
                failure = failure or future.exception()
                log(f"[study] {step.key} failed after {wall_s:.1f} s: {future.exception()!r}")
                continue
            result = future.result()
            if result is None:
                out_of_budget = True
                log(f"[study] time budget used during {step.key} after {wall_s:.1f} s (checkpointed); "
                    "run the same command again to resume")
                continue
            write_marker(out, step, wanted, result, wall_s)
            done.add(step.key)
            outcome.ran.append(step.key)
            log(f"[study] {step.key} done in {wall_s:.1f} s")
    if failure is not None:
        raise failure
    outcome.stopped_at = next((s.key for s in steps if s.key not in done), "")
    return outcome


def run_study_step(cfg: StudyConfig, step: Step, step_dir: Path, deadline: float) -> dict | None:
    """Run one step of the study (in this process or a worker process); None when the budget stopped it."""
    from gj_warp.study.evaluation import run_evaluation_step
    from gj_warp.study.training import run_sae_step, run_training_step

    if step.kind == "sae":
        return run_sae_step(cfg, step)
    if step.kind == "train":
        return run_training_step(cfg, step, deadline - time.monotonic())
    return run_evaluation_step(cfg, step, step_dir)


def step_fingerprint(cfg: StudyConfig, step: Step) -> dict:
    """The settings a step's result depends on."""
    from gj_warp.study.training import learning_fields, sae_train_config, train_config

    if step.kind == "sae":
        data = asdict(sae_train_config(cfg, step.model))
        return {k: v for k, v in data.items() if k not in ("device", "output_dir", "checkpoint_path", "num_threads")}
    evaluation = {"episodes": cfg.eval_episodes, "num_envs": min(cfg.eval_num_envs, cfg.eval_episodes),
                  "seed": cfg.eval_seed, "log_envs": cfg.log_eval_envs}
    if step.kind == "baseline":
        task = cfg.task_env(step.task)
        return {"policy": step.policy, "num_humans": step.num_humans, "episode_steps": task["episode_steps"],
                "reward_preset": task["reward_preset"], **evaluation}
    fields = learning_fields(train_config(cfg, step))
    fields.pop("device", None)
    encoder = Path(fields["net"]["encoder"])
    if encoder.is_relative_to(cfg.out):  # the study's own autoencoder: relative, so a moved study folder resumes
        fields["net"]["encoder"] = encoder.relative_to(cfg.out).as_posix()
    return {"train": fields, **(evaluation if step.kind == "evaluate" else {})}


def training_estimates(cfg: StudyConfig, steps: list[Step]) -> dict[tuple[str, str], float]:
    """(configuration, task) → the mean training time of its done runs; ("", "") → the longest done run's."""
    seconds: dict[tuple[str, str], list[float]] = {}
    for step in steps:
        marker = read_marker(cfg.out, step.key) if step.kind == "train" else None
        if marker is not None:
            seconds.setdefault((step.config, step.task), []).append(float(marker["result"].get("train_wall_s", 0.0)))
    estimates = {key: sum(v) / len(v) for key, v in seconds.items()}
    estimates[("", "")] = max((max(v) for v in seconds.values()), default=0.0)
    return estimates


def step_reserve(cfg: StudyConfig, step: Step, estimates: dict | None = None) -> float:
    """Seconds a step needs left to start (beyond the report's reserve)."""
    if step.kind == "train" and cfg.whole_steps and estimates:
        return estimates.get((step.config, step.task), estimates[("", "")])
    if step.kind == "sae":
        return 60.0 * cfg.sae_max_minutes
    if step.kind in ("evaluate", "baseline"):
        return cfg.eval_reserve_s
    return 0.0


def _executor(cfg: StudyConfig):
    """A pool of ``cfg.workers`` processes (spawned: CUDA cannot be forked), or nothing for one worker."""
    if cfg.workers <= 1:
        return contextlib.nullcontext(None)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(cfg.workers, mp_context=multiprocessing.get_context("spawn"))


def record_invocation(cfg: StudyConfig, outcome: RunOutcome, command: str) -> None:
    """Append what this invocation did to <out>/invocations.jsonl (the report's record of how the study ran)."""
    from gj_warp.results import device_name, git_commit

    path = Path(cfg.out) / INVOCATIONS
    lines = path.read_text().splitlines() if path.is_file() else []
    lines.append(json.dumps({
        "finished": datetime.datetime.now().isoformat(timespec="seconds"), "seconds": round(outcome.seconds, 1),
        "ran": len(outcome.ran), "stopped_at": outcome.stopped_at, "command": command or "(not recorded)",
        "device": device_name(cfg.device), "commit": git_commit(), "workers": cfg.workers}))
    atomic_write_text(path, "\n".join(lines) + "\n")


FORGOTTEN = "forgotten.jsonl"
"""<out>/forgotten.jsonl: the steps a fresh machine had to redo because their weights stayed on a lost one."""


def forget_lost_weights(cfg: StudyConfig, steps: list[Step], log: Callable[[str], None] = print) -> list[str]:
    """Unmark the done steps whose weights a later step still needs but that the state does not hold.

    The committed state of a study keeps markers, metrics and evaluations but no training checkpoints (a camera
    run's is ~200 MB) and no ConvAE (0.5 GB). On a fresh machine a run that was trained but not yet evaluated
    therefore trains again, and so does an autoencoder whose configurations are not all trained yet (the runs
    trained before keep the earlier pretraining; <out>/forgotten.jsonl records each such step)."""
    from gj_warp.ppo.checkpoint import CHECKPOINT_NAME
    from gj_warp.study.plan import eval_key, encoder_of
    from gj_warp.study.training import sae_checkpoint

    out = Path(cfg.out)
    done = {s.key for s in steps if marker_path(out, s.key).is_file()}
    forgotten: list[tuple[str, str]] = []
    for step in steps:
        if (step.kind == "train" and step.key in done and eval_key(step.group, step.config, step.seed) not in done
                and not (out / step.key / CHECKPOINT_NAME).is_file()):
            forgotten.append((step.key, "trained, not evaluated, checkpoint absent"))
    untrained = {s.config for s in steps if s.kind == "train" and (s.key not in done or s.key in dict(forgotten))}
    for step in steps:
        needed = any(encoder_of(config) == step.model for config in untrained)
        if step.kind == "sae" and step.key in done and needed and not sae_checkpoint(cfg, step.model).is_file():
            forgotten.append((step.key, "pretrained, weights absent, configurations left to train"))
    lines = (out / FORGOTTEN).read_text().splitlines() if (out / FORGOTTEN).is_file() else []
    for key, why in forgotten:
        marker_path(out, key).unlink()
        log(f"[study] {key}: {why}; it runs again")
        lines.append(json.dumps({"key": key, "why": why,
                                 "date": datetime.datetime.now().isoformat(timespec="seconds")}))
    if forgotten:
        atomic_write_text(out / FORGOTTEN, "\n".join(lines) + "\n")
    return [key for key, _ in forgotten]


def run_study(cfg: StudyConfig, command: str = "", log: Callable[[str], None] = print) -> RunOutcome:
    """Run (or resume) the study, then write its figures and RESULTS.md sections."""
    from gj_warp.study.report import write_report

    started = time.monotonic()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    outcome = RunOutcome()
    if not cfg.report_only:
        deadline = started + 60.0 * cfg.max_minutes - cfg.report_reserve_s if cfg.max_minutes else math.inf
        steps = plan(cfg)
        forget_lost_weights(cfg, steps, log)
        estimates = training_estimates(cfg, steps) if cfg.whole_steps else None
        with _executor(cfg) as executor:
            outcome = run_steps(steps, out, functools.partial(run_study_step, cfg),
                                lambda step: step_fingerprint(cfg, step), deadline,
                                lambda step: step_reserve(cfg, step, estimates), log, executor, cfg.workers,
                                prerequisites)
        outcome.seconds = time.monotonic() - started
        record_invocation(cfg, outcome, command)
    write_report(cfg, log=log)
    if cfg.report_only:
        log(f"[study] report regenerated from {out} in {time.monotonic() - started:.0f} s")
        return outcome
    log(f"[study] {len(outcome.ran)} steps run, {len(outcome.skipped)} already done"
        + (f", stopped before finishing {outcome.stopped_at}" if outcome.stopped_at else "")
        + f"; {time.monotonic() - started:.0f} s in this invocation")
    return outcome
