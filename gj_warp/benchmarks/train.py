"""Training env-steps/s end to end (rollout + GAE + update), per training configuration (issue: PPO).

Each configuration is a preset of gj_warp.ppo run for ``warmup`` + ``iterations`` iterations on a fresh
env; the rate is env steps over the wall time of the timed iterations (each iteration ends with the
trainer's one host read, so device work is finished). ``per CPU-second`` divides by the process's CPU time
instead: the rate of one uncontended core, steadier than wall time on a shared CPU.
"""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import get_args

from gj_warp.config import CameraLayout
from gj_warp.errors import ConfigError
from gj_warp.ppo.config import EncoderLayout
from gj_warp.ppo.presets import preset
from gj_warp.ppo.trainer import train
from gj_warp.results import atomic_write_text

SECTION = "train"
ENCODER_FORMS = ("preset", "eager", "eager-fused", "compiled")
ENCODER_PRECISIONS = ("preset", "bf16", "fp32")
ENCODER_LAYOUTS = ("preset", *get_args(EncoderLayout))
UPDATES = ("preset", "eager", "graph")
ROLLOUTS = ("preset", "eager", "graph")
NETWORK_PRECISIONS = ("preset", "fp32", "bf16")
CAMERA_LAYOUTS = ("preset", *get_args(CameraLayout))
TITLE = "PPO training: env-steps/s end to end (rollout + update)"


@dataclass(frozen=True)
class Config:
    device: str = "cpu"
    """'cpu' or 'cuda[:N]'."""
    presets: list[str] = field(default_factory=lambda: ["quick", "vector-ff", "vector-lstm", "camera_speed-saev-ff"])
    """Training presets to measure; ``NAME@N`` runs a preset with N envs (e.g. vector-ff@16384: the
    throughput shape, whose 8 minibatches are then 131,072 samples each)."""
    num_envs: int = 0
    """Envs per vector configuration (0: each preset's own)."""
    camera_num_envs: int = 0
    """Envs per camera configuration (0: the preset's own; on a CPU use a few: every env-step renders and
    encodes a 96×96 frame, about a thousand times the work of a vector step)."""
    iterations: int = 5
    """Timed iterations per configuration."""
    warmup: int = 2
    """Iterations run before timing (kernel loading, allocator warm-up)."""
    encoder: str = ""
    """Camera presets: a frozen-encoder name or checkpoint path instead of the preset's (e.g. before one ships)."""
    encoder_forms: list[str] = field(default_factory=lambda: ["preset"])
    """Camera presets: run each once per form of the frozen encoder: 'preset' (as the preset has it), 'eager' (ATen's
    ops around the convolutions), 'eager-fused' (in bf16 on CUDA each convolution's bias and ELU one Triton kernel,
    NetConfig.encoder_fused_epilogue, on by default), 'compiled' (torch.compile, NetConfig.encoder_compile; its
    warm-up iterations then include the compilation)."""
    encoder_precisions: list[str] = field(default_factory=lambda: ["preset"])
    """Camera presets: run each once per precision of the frozen encoder: 'preset' (the preset's choice on this
    machine), 'bf16', 'fp32' (NetConfig.encoder_bf16)."""
    encoder_layouts: list[str] = field(default_factory=lambda: ["preset"])
    """Camera presets: run each once per layout of the frozen encoder's convolutions: 'preset', 'direct',
    'space_to_depth' (NetConfig.encoder_layout)."""
    updates: list[str] = field(default_factory=lambda: ["preset"])
    """Run each configuration once per form of the PPO update: 'preset' (TrainConfig's default: CUDA graphs where
    they can run), 'eager', 'graph' (each minibatch one captured CUDA graph, TrainConfig.update_graph; CUDA,
    feed-forward, one process: elsewhere the row says why not)."""
    rollouts: list[str] = field(default_factory=lambda: ["preset"])
    """Run each configuration once per form of the rollout step: 'preset' (TrainConfig's default: a CUDA graph where
    it can run), 'eager', 'graph' (each env step with its policy and frozen encoder one captured CUDA graph,
    TrainConfig.rollout_graph; CUDA, one process: elsewhere the row says why not)."""
    network_precisions: list[str] = field(default_factory=lambda: ["preset"])
    """Run each configuration once per precision of the policy and value networks: 'preset', 'fp32' (TF32 matmuls on
    CUDA, TrainConfig.tf32), 'bf16' (their hidden layers under bf16 autocast, NetConfig.networks_bf16)."""
    camera_layouts: list[str] = field(default_factory=lambda: ["preset"])
    """Camera presets: run each once per thread layout of the env's renderer: 'preset', or one of EnvConfig.camera_layout's
    ('auto', 'pixel', 'column', ...)."""
    profile: str = ""
    """A folder: after each row's timed run, run it once more under torch.profiler and write there what took
    the time (PRESET-FORM.txt: operators and kernels by device time, then by host time). '' = off."""

    def __post_init__(self) -> None:
        check_counts(self)


def check_counts(cfg) -> None:
    """ConfigError unless a benchmark's counts can be timed (iterations ≥ 1, the rest ≥ 0) and its encoder forms
    are known."""
    from gj_warp.config import checks_are_deferred

    if checks_are_deferred():
        return
    for name, allowed in (("encoder_forms", ENCODER_FORMS), ("encoder_precisions", ENCODER_PRECISIONS),
                          ("encoder_layouts", ENCODER_LAYOUTS), ("updates", UPDATES),
                          ("rollouts", ROLLOUTS), ("network_precisions", NETWORK_PRECISIONS),
                          ("camera_layouts", CAMERA_LAYOUTS)):
        chosen = getattr(cfg, name, ["preset"])
        if not chosen or any(value not in allowed for value in chosen):
            raise ConfigError(f"--{name.replace('_', '-')} = {chosen!r}; allowed: one or more of {', '.join(allowed)}")
    lows = {"iterations": 1, "warmup": 0, "num_envs": 0, "camera_num_envs": 0}
    for name, low in lows.items():
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ConfigError(f"--{name.replace('_', '-')} = {value!r} is out of range; allowed: an int >= {low}")


def fitting_minibatches(run, num_envs: int) -> int:
    """The preset's minibatches per epoch, halved until they divide the samples (or, when recurrent, the
    sequences) of ``num_envs`` envs: a benchmark may run fewer envs than the preset."""
    samples = num_envs * run.ppo.num_steps
    units = samples // run.ppo.seq_len if run.net.recurrent else samples
    minibatches = run.ppo.num_minibatches
    while units % minibatches:
        minibatches //= 2
    return minibatches


def preset_at(name: str, vector_envs: int = 0, camera_envs: int = 0):
    """The preset ``NAME`` or ``NAME@N`` (N envs) as a TrainConfig, its env at N envs, else at ``vector_envs`` or
    ``camera_envs`` (0: the preset's own), its minibatches per epoch fitted to them (fitting_minibatches)."""
    name, _, envs = name.partition("@")
    run = preset(name)
    num_envs = vector_envs if run.env.obs_mode == "vector" else camera_envs
    if envs:
        if not envs.isdigit() or int(envs) < 1:
            raise ConfigError(f"preset {name}@{envs}: expected NAME@N with N a positive number of envs")
        num_envs = int(envs)
    env = run.env.replace(num_envs=num_envs) if num_envs else run.env
    ppo = dataclasses.replace(run.ppo, num_minibatches=fitting_minibatches(run, env.num_envs))
    return dataclasses.replace(run, env=env, ppo=ppo)


def _configure(cfg: Config, name: str, out: str, form: str = "preset", precision: str = "preset",
               layout: str = "preset", update: str = "preset", rollout: str = "preset", networks: str = "preset",
               render: str = "preset"):
    run = preset_at(name, cfg.num_envs, cfg.camera_num_envs)
    compiled = run.net.encoder_compile if form == "preset" else form == "compiled" and run.env.obs_mode != "vector"
    fused = run.net.encoder_fused_epilogue if form == "preset" else form == "eager-fused"
    bf16 = run.net.encoder_bf16 if precision == "preset" else precision == "bf16" and run.env.obs_mode != "vector"
    layout = run.net.encoder_layout if layout == "preset" or run.env.obs_mode == "vector" else layout
    networks_bf16 = run.net.networks_bf16 if networks == "preset" else networks == "bf16"
    net = dataclasses.replace(run.net, encoder=cfg.encoder or run.net.encoder, encoder_compile=compiled, encoder_bf16=bf16,
                              encoder_layout=layout, networks_bf16=networks_bf16, encoder_fused_epilogue=fused)
    env = run.env if render == "preset" or run.env.obs_mode == "vector" else run.env.replace(camera_layout=render)
    update_graph = run.update_graph if update == "preset" else update == "graph"
    rollout_graph = run.rollout_graph if rollout == "preset" else rollout == "graph"
    run = dataclasses.replace(run, env=env, net=net, update_graph=update_graph, rollout_graph=rollout_graph)
    return dataclasses.replace(run,
                               total_steps=run.batch_size * (cfg.warmup + cfg.iterations), device=cfg.device,
                               out=out, progress=False, checkpoint_every=10**6,
                               best_every=0)  # best.pt's evaluations are not training throughput


def _encoder_form(net, device: str | None = None) -> str:
    """How a camera run's frozen encoder ran: bf16 or float32, compiled or eager (an eager bf16 one with the fused
    epilogue said so), space-to-depth or direct. With ``device``, the fused epilogue as it ran there."""
    fused = net.encoder_bf16 and not net.encoder_compile and net.encoder_fused_epilogue
    epilogue = (_fused_as_run(device) if device is not None else ", fused epilogue") if fused else ""
    return (("bf16" if net.encoder_bf16 else "fp32") + (", compiled" if net.encoder_compile else "")
            + epilogue + (", space-to-depth" if net.encoder_layout == "space_to_depth" else ""))


def _fused_as_run(device: str) -> str:
    """The fused epilogue as FrozenEncoder ran it on ``device``: a row asked to fuse whose device lacks the kernels, or
    whose once-per-device check (gj_warp.sae.epilogue.check, cached, so asked again here for free) kept ATen's ops or
    ATen's ELU, says so rather than claim what did not run."""
    import torch

    from gj_warp.sae import epilogue

    where = torch.device(device)
    if not epilogue.available(where):
        return ", fused epilogue unavailable (ATen's ops)"
    found = epilogue.check(where)
    if not found.usable:
        return ", fused epilogue failed its check (ATen's ops)"
    return ", fused epilogue" if found.fuses_elu else ", fused epilogue (ATen's ELU)"


def _render_layout(run_cfg) -> str:
    """The thread layout a camera run's renderer draws in ('auto' resolved as CameraRenderer resolves it)."""
    from gj_warp.camera import auto_layout

    env = run_cfg.env
    if env.camera_layout != "auto":
        return env.camera_layout
    return auto_layout(env.camera_traversal, run_cfg.device.partition(":")[0], env.num_envs, env.camera_height,
                       env.camera_width)


def profile_run(run_cfg, path: Path) -> None:
    """Train ``run_cfg`` again under torch.profiler (same process, so kernels, cuDNN's choices and the allocator are
    warm; torch.compile builds a new encoder from its cache) and write its operator tables to ``path``."""
    import torch
    from torch.profiler import ProfilerActivity, profile

    on_cuda = torch.device(run_cfg.device).type == "cuda"
    with profile(activities=[ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if on_cuda else [])) as prof:
        result = train(run_cfg)
        if on_cuda:
            torch.cuda.synchronize()
    table = prof.key_averages()
    device_sort = "device_time_total" if on_cuda else "cpu_time_total"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, "\n".join([
        f"{run_cfg.preset}, {run_cfg.env.num_envs} envs"
        + (f", encoder {_encoder_form(run_cfg.net, run_cfg.device)}" if run_cfg.env.obs_mode != "vector" else "") + f", on {run_cfg.device}: "
        f"{result.global_step} env-steps in {result.wall_s:.2f} s of training under the profiler, which slows host "
        "work (the tables also count train()'s set-up, such as the networks' initialisation)",
        f"by {device_sort}:", table.table(sort_by=device_sort, row_limit=40, max_name_column_width=70),
        "by self_cpu_time_total (host work):", table.table(sort_by="self_cpu_time_total", row_limit=25,
                                                           max_name_column_width=70), ""]))


def run(cfg: Config) -> list[dict]:
    rows = []
    def camera(name: str) -> bool:
        return preset(name.partition("@")[0]).env.obs_mode != "vector"

    runs = [(name, dict(form=form, precision=precision, layout=layout, update=update, rollout=rollout,
                        networks=networks, render=render)) for name in cfg.presets
            for precision in (cfg.encoder_precisions if camera(name) else ["preset"])
            for layout in (cfg.encoder_layouts if camera(name) else ["preset"])
            for form in (cfg.encoder_forms if camera(name) else ["preset"])
            for render in (cfg.camera_layouts if camera(name) else ["preset"])
            for networks in cfg.network_precisions
            for update in cfg.updates for rollout in cfg.rollouts]
    for name, choice in runs:
        with tempfile.TemporaryDirectory() as out:
            run_cfg = _configure(cfg, name, out, **choice)
            for what, can, where in (("update", run_cfg.captures_update, "on CUDA, feed-forward, in one process"),
                                     ("rollout", run_cfg.captures_rollout, "on CUDA, in one process")):
                if choice[what] == "graph" and not can:
                    rows.append({"preset": name, "device": cfg.device, "N": run_cfg.env.num_envs, what: "graph",
                                 "env-steps/s": f"not run: the {what} is captured only {where}"})
                    break
            else:
                profile = Path(cfg.profile) / _profile_name(name, choice) if cfg.profile else None
                rows.append(_timed_row(cfg, run_cfg, name, out, profile))
    return rows


def _profile_name(name: str, choice: dict) -> str:
    """PRESET-FORM[-PRECISION][-LAYOUT][-UPDATE][-rollout-R][-networks-P][-render-L].txt: the row's options that are not
    the preset's own."""
    parts = [name.replace("@", "-"), choice["form"]]
    parts += [choice[key] for key in ("precision", "layout", "update") if choice[key] != "preset"]
    parts += [f"{key}-{choice[key]}" for key in ("rollout", "networks", "render") if choice[key] != "preset"]
    return "-".join(parts) + ".txt"


def _timed_row(cfg: Config, run_cfg, name: str, out: str, profile: Path | None) -> dict:
    """Train ``run_cfg`` (and profile it into ``profile`` when given) and return its row: rates over the timed
    iterations."""
    try:
        result = train(run_cfg)
    except Exception as err:  # a configuration that cannot run here (e.g. no encoder yet) is reported, not fatal
        return {"preset": name, "device": cfg.device, "N": run_cfg.env.num_envs,
                "env-steps/s": f"not run: {type(err).__name__}: {err}"[:160]}
    from gj_warp.ppo.run_log import read_metrics

    timed = read_metrics(result.run_dir)[cfg.warmup:]
    if profile is not None:
        profile_run(dataclasses.replace(run_cfg, out=out + "/profiled"), profile)
    wall = sum(run_cfg.batch_size / r["sps"] for r in timed)
    steps = run_cfg.batch_size * len(timed)
    rollout_s, update_s = sum(r["rollout_s"] for r in timed), sum(r["update_s"] for r in timed)
    return {"preset": name, "device": cfg.device, "N": run_cfg.env.num_envs, "T": run_cfg.ppo.num_steps,
            "hidden": "x".join(map(str, run_cfg.net.hidden)), "lstm": run_cfg.net.lstm_size,
            "networks": "bf16" if run_cfg.net.networks_bf16 else "fp32",
            "encoder": _encoder_form(run_cfg.net, run_cfg.device) if run_cfg.env.obs_mode != "vector" else "",
            "update": "graph" if run_cfg.captures_update else "eager",
            "rollout": "graph" if run_cfg.captures_rollout else "eager",  # train() steps a GroupJoinEnv
            "render": _render_layout(run_cfg) if run_cfg.env.obs_mode != "vector" else "",
            "env-steps/s": steps / wall, "per CPU-second": steps / sum(r["cpu_s"] for r in timed),
            "rollout share": rollout_s / (rollout_s + update_s), "iterations timed": len(timed)}
