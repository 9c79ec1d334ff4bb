"""The list of steps a study runs, in the order it runs them.

A step is one unit of work with its own folder under the study's ``out`` and a ``done.json`` marker there
once it has finished: pretraining an autoencoder, training one (configuration, seed) of a group, evaluating
that run, or evaluating a baseline for a group size and task. Groups: ``main`` (the thesis' configurations with
K = 2 on the default task), ``thesis-task`` (the same on the thesis' own task: v0.2a reward, world-frame vectors,
5 s episodes), ``humans<K>`` (beyond the thesis: K humans), ``ablation`` (the original's camera learning rate and
batch). Training runs go seed-major (seed 0 of every configuration first), so a study stopped by its
time budget already has one seed of everything; each evaluation follows its training run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from gj_warp.study.config import StudyConfig

StepKind = Literal["sae", "train", "evaluate", "baseline"]
BASELINE_POLICIES = ("random", "sfm", "straight")
SAE_MODELS = {"saev": "SAEV", "convae": "ConvAE"}
"""The autoencoders of SPEC §7 the study pretrains: the model name of SAETrainConfig → its label."""


@dataclass(frozen=True)
class Group:
    """Configurations trained and evaluated together on one env setting."""

    name: str
    """main, humans3, humans4, ..., ablation."""
    num_humans: int
    """K of every env of the group."""
    configs: tuple[str, ...]
    """The configurations (preset names) trained in the group."""
    ablation: bool = False
    """Trained with the original's camera learning rate and minibatch size."""
    task: str = "default"
    """'default' (the study's own episode limit, reward and frame) or 'thesis' (SPEC §1, §5, §6's task)."""


@dataclass(frozen=True)
class Step:
    """One unit of work of the study; ``key`` is its folder under ``out`` and its name in logs."""

    kind: StepKind
    key: str
    group: str = ""
    config: str = ""
    seed: int = -1
    num_humans: int = 2
    model: str = ""
    """sae steps: 'saev' or 'convae'."""
    policy: str = ""
    """baseline steps: 'random', 'sfm' or 'straight'."""
    task: str = "default"
    """The group's task (Group.task)."""


def encoder_of(config: str) -> str:
    """The autoencoder a configuration's camera features come from ('' for vector configurations)."""
    if config.startswith("vector"):
        return ""
    return "convae" if "-convae-" in config else "saev"


def groups(cfg: StudyConfig) -> list[Group]:
    """The study's groups: main, then one per extra group size, then the ablation."""
    out = [Group("main", 2, cfg.configs)]
    if cfg.thesis_task_configs:
        out.append(Group("thesis-task", 2, cfg.thesis_task_configs, task="thesis"))
    out += [Group(f"humans{k}", k, cfg.humans_configs) for k in cfg.humans if cfg.humans_configs]
    if cfg.ablation_config:
        out.append(Group("ablation", 2, (cfg.ablation_config,), ablation=True))
    return out


def run_key(group: str, config: str, seed: int) -> str:
    """Folder of a training run."""
    return f"train/{group}/{config}/seed{seed}"


def eval_key(group: str, config: str, seed: int) -> str:
    """Folder of a training run's evaluation."""
    return f"eval/{group}/{config}/seed{seed}"


def baseline_key(num_humans: int, policy: str, task: str = "default") -> str:
    """Folder of a baseline's evaluation with K humans (on the thesis' task: thesis-K<K>)."""
    return f"eval/baselines/{'thesis-' if task == 'thesis' else ''}K{num_humans}/{policy}"


def sae_key(model: str) -> str:
    """Folder of an autoencoder's pretraining."""
    return f"sae/{model}"


def prerequisites(step: Step) -> tuple[str, ...]:
    """Keys of the steps that must be done before ``step`` starts: a run before its evaluation, an autoencoder
    before the runs that use its features."""
    if step.kind == "evaluate":
        return (run_key(step.group, step.config, step.seed),)
    if step.kind == "train" and encoder_of(step.config):
        return (sae_key(encoder_of(step.config)),)
    return ()


def plan(cfg: StudyConfig) -> list[Step]:
    """Every step of the study, in order (see the module docstring)."""
    study_groups = groups(cfg)
    encoders = {encoder_of(c) for g in study_groups for c in g.configs} - {""}
    steps = [Step("sae", sae_key(m), model=m) for m in SAE_MODELS if m in encoders]
    baselines_done: set[tuple[int, str]] = set()
    for group in study_groups:
        if (group.num_humans, group.task) not in baselines_done:
            baselines_done.add((group.num_humans, group.task))
            steps += [Step("baseline", baseline_key(group.num_humans, p, group.task), num_humans=group.num_humans,
                           policy=p, task=group.task) for p in BASELINE_POLICIES]
        for seed in range(cfg.seeds):
            for config in group.configs:
                common = dict(group=group.name, config=config, seed=seed, num_humans=group.num_humans, task=group.task)
                steps.append(Step("train", run_key(group.name, config, seed), **common))
                steps.append(Step("evaluate", eval_key(group.name, config, seed), **common))
    return steps
