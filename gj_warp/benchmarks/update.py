"""The PPO update alone, per iteration: update_epochs passes of num_minibatches minibatches over one rollout's
samples (the preset's networks: forward, PPO loss, backward, gradient clip, fused Adam), on random inputs.

Each preset runs with its networks in float32 ('float32': TF32 matmuls on CUDA, TrainConfig.tf32, as the thesis
presets train) and with their hidden layers under bf16 autocast ('bf16', NetConfig.networks_bf16, as
camera_speed-saev-ff-n4096 trains on CUDA). The update runs eagerly; on CUDA the row also gives the GPU time of one
iteration summed over its kernels by torch.profiler, the update's cost where the host is not what bounds it (as
when it runs as CUDA graphs at 4,096 envs): issue 16's 80 % criterion weighs that time against the encoder's.
Feed-forward presets only (a recurrent update replays sequences).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import torch

from gj_warp.benchmarks import synchronize
from gj_warp.errors import ConfigError

SECTION = "update"
TITLE = "PPO update: seconds per iteration, float32 (TF32 on CUDA) and bf16 autocast"
PRECISIONS = ("float32", "bf16")


@dataclass(frozen=True)
class Config:
    device: str = "cpu"
    """'cpu' or 'cuda[:N]'."""
    presets: list[str] = field(default_factory=lambda: ["camera_speed-saev-ff@4096"])
    """Feed-forward training presets; ``NAME@N`` with N envs (samples per iteration: N x the preset's steps)."""
    num_minibatches: int = 0
    """Minibatches per epoch (0: the preset's, halved until they divide the samples; the 4,096-env learning runs of
    RESULTS.md seeds-gpu-camera-4096 used 32)."""
    precisions: list[str] = field(default_factory=lambda: list(PRECISIONS))
    """'float32' (as the thesis presets train) and/or 'bf16' (NetConfig.networks_bf16)."""
    iterations: int = 2
    """Timed iterations per row, after one untimed."""

    def __post_init__(self) -> None:
        from gj_warp.config import checks_are_deferred

        if checks_are_deferred():
            return
        if not self.precisions or any(p not in PRECISIONS for p in self.precisions):
            raise ConfigError(f"--precisions = {self.precisions!r}; allowed: one or more of {', '.join(PRECISIONS)}")
        for name, low in (("iterations", 1), ("num_minibatches", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"--{name.replace('_', '-')} = {value!r} is out of range; allowed: an int >= {low}")


def _network_shape(run, device: torch.device) -> tuple[int, int, int]:
    """(network input width, its speed inputs, action width) of the preset: its observation transform's."""
    from gj_warp.env import GroupJoinEnv
    from gj_warp.ppo.observations import make_observation_transform

    env = GroupJoinEnv(run.env.replace(num_envs=1), device=device)
    transform = make_observation_transform(env, run.net)
    return transform.input_dim, transform.speed_dim, int(env.single_action_space.shape[0])


def _iteration(agent, optimizer, batch: dict, run, minibatches: int, generator) -> None:
    """One iteration's update over ``batch`` (samples along dim 0): trainer.py's step 4 for timing, its work without
    the NaN guard's watch, the loss metrics or the CUDA graph; the agent's NetConfig sets its precision."""
    from gj_warp.ppo.loss import ppo_loss

    ppo, device = run.ppo, batch["inputs"].device
    samples = batch["inputs"].shape[0]
    size = samples // minibatches
    for _ in range(ppo.update_epochs):
        order = torch.randperm(samples, generator=generator, device=device)
        for m in range(minibatches):
            mb = {k: v[order[m * size:(m + 1) * size]] for k, v in batch.items()}
            mean = agent.policy.step(mb["inputs"], None)[0]
            value = agent.value.step(mb["inputs"], None)[0].squeeze(-1)
            loss, _ = ppo_loss(agent.log_prob(mean, mb["actions"]), mb["logprobs"], mb["advantages"],
                               value, mb["values"], mb["returns"], agent.entropy(), ppo.clip_coef,
                               ppo.ent_coef, ppo.vf_coef, ppo.clip_vloss, norm_adv=ppo.norm_adv)
            optimizer.zero_grad(set_to_none=False)
            loss.backward()
            if ppo.max_grad_norm > 0:
                torch.nn.utils.clip_grad_norm_(agent.parameters(), ppo.max_grad_norm)
            optimizer.step()


def _gpu_seconds(fn) -> float:
    """Device time of fn()'s kernels, summed by torch.profiler (CUDA only)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CUDA]) as prof:
        fn()
        torch.cuda.synchronize()
    return sum(event.self_device_time_total for event in prof.key_averages()) / 1e6


def run(cfg: Config) -> list[dict]:
    from gj_warp.benchmarks.train import preset_at
    from gj_warp.ppo.networks import Agent
    from gj_warp.warp_runtime import resolve_device

    device = resolve_device(cfg.device)
    rows = []
    for name in cfg.presets:
        run_cfg = preset_at(name)
        if device.type == "cuda":
            torch.backends.cuda.matmul.allow_tf32 = run_cfg.tf32  # as the trainer sets it
        if run_cfg.net.recurrent:
            raise ConfigError(f"bench.py update measures feed-forward presets; {name!r} is recurrent")
        samples = run_cfg.env.num_envs * run_cfg.ppo.num_steps
        minibatches = cfg.num_minibatches or run_cfg.ppo.num_minibatches  # preset_at fitted the preset's
        if samples % minibatches:
            raise ConfigError(f"--num-minibatches = {minibatches} does not divide {name}'s {samples} samples")
        input_dim, speed_dim, action_dim = _network_shape(run_cfg, device)
        batch = {"inputs": torch.randn(samples, input_dim), "actions": torch.randn(samples, action_dim).clamp(-1, 1),
                 "logprobs": torch.randn(samples) - 2.0, "advantages": torch.randn(samples),
                 "values": torch.randn(samples), "returns": torch.randn(samples)}
        batch = {k: v.to(device) for k, v in batch.items()}
        for precision in cfg.precisions:
            torch.manual_seed(0)
            net = dataclasses.replace(run_cfg.net, networks_bf16=precision == "bf16")
            agent = Agent(input_dim, action_dim, net, speed_dim=speed_dim).to(device)
            optimizer = torch.optim.Adam(agent.parameters(), lr=run_cfg.ppo.learning_rate, eps=run_cfg.ppo.adam_eps,
                                         fused=True)
            generator = torch.Generator(device=device)
            generator.manual_seed(0)

            def iteration():
                _iteration(agent, optimizer, batch, run_cfg, minibatches, generator)

            iteration()  # allocations, cuBLAS heuristics
            synchronize(device)
            start = time.perf_counter()
            for _ in range(cfg.iterations):
                iteration()
            synchronize(device)
            seconds = (time.perf_counter() - start) / cfg.iterations
            gpu = _gpu_seconds(iteration) if device.type == "cuda" else None
            rows.append({"preset": name, "device": str(device), "samples": samples,
                         "minibatches": f"{run_cfg.ppo.update_epochs} x {minibatches} x {samples // minibatches}",
                         "hidden": "x".join(map(str, run_cfg.net.hidden)), "precision": precision,
                         "s/iteration": round(seconds, 4), "GPU s/iteration": "" if gpu is None else round(gpu, 4)})
    return rows
