"""One process of the 2-process gloo jobs of tests/test_distributed.py (started by torchrun; not a test module).

    python -m torch.distributed.run --nproc-per-node=2 ... tests/distributed_worker.py train OUT
        equivalence run (shared action-noise table, recording hooks) and a resume check; each rank saves
        what it saw to OUT/rank<r>.pt
    python -m torch.distributed.run --nproc-per-node=2 ... tests/distributed_worker.py cli MODE:RANK:STEP ARGS...
        scripts/train.py ARGS with a fault on one rank at its STEP-th env step: MODE 'raise' or 'hang'

The helpers (configs, the noise table, the recording hooks, ConcatEnv) are shared with the test, which runs
the 1-process reference in its own process.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import runpy
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import gj_warp.warp_runtime  # noqa: E402,F401  (quiets Warp before anything imports it)
from gj_warp.config import EnvConfig  # noqa: E402
from gj_warp.ppo.checkpoint import env_state_dict, load_env_state  # noqa: E402
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig  # noqa: E402
from gj_warp.ppo.distributed import RANK_SEED_STRIDE, DistributedSync  # noqa: E402
from gj_warp.ppo.networks import Agent  # noqa: E402
from gj_warp.ppo.sync import LocalSync  # noqa: E402
from gj_warp.ppo.trainer import train  # noqa: E402

ENVS_PER_RANK = 4
NUM_STEPS = 8
SEED = 3


def tiny_config(out: Path, num_envs: int, iterations: int, world_size: int = 1, **changes) -> TrainConfig:
    """GroupJoinEnv with short episodes (truncations inside the first rollout), a 16×16 net, no progress bar."""
    ppo = dict(num_steps=NUM_STEPS, num_minibatches=1, update_epochs=2, learning_rate=3e-3)
    ppo.update(changes.pop("ppo", {}))
    return TrainConfig(env=EnvConfig(num_envs=num_envs, num_humans=2, episode_steps=6),
                       ppo=PPOConfig(**ppo), net=NetConfig(hidden=(16, 16)), seed=SEED,
                       total_steps=num_envs * NUM_STEPS * world_size * iterations, out=str(out), progress=False,
                       checkpoint_every=1000, **changes)


@contextlib.contextmanager
def table_noise(offset: int, width: int):
    """Replace the policy's action noise by row offset.. of a (width, A) table drawn anew each step from a
    fixed seed: env j of a 1-process run on ``width`` envs and env j − offset of the rank that holds it
    get the same noise (the trainer's own noise comes from a per-rank generator and cannot line up)."""
    calls = [0]

    def sample(self, mean, generator):
        table = torch.randn((width, mean.shape[1]), generator=torch.Generator().manual_seed(1000 + calls[0]))
        calls[0] += 1
        return mean + torch.exp(self.log_std) * table[offset:offset + mean.shape[0]].to(mean.device)

    original = Agent.sample
    Agent.sample = sample
    try:
        yield
    finally:
        Agent.sample = original


class RecordingHooks:
    """Keeps the first value of each exchange (first minibatch's gradient, first rollout's normaliser moments,
    first iteration's episode statistics and loss metrics), the initial parameters and the live parameters."""

    def keep(self, name: str, value):
        self.__dict__.setdefault("records", {}).setdefault(name, _clone(value))
        return value

    def broadcast_parameters(self, params):
        super().broadcast_parameters(params)
        self.keep("initial_parameters", params)

    def gradients(self, params):
        super().gradients(params)
        self.params = params
        self.keep("gradients", [p.grad for p in params])

    def moments(self, *moments):
        return self.keep("moments", super().moments(*moments))

    def statistics(self, stats):
        return self.keep("statistics", super().statistics(stats))

    def average(self, values):
        return self.keep("losses", super().average(values))


class RecordingLocalSync(RecordingHooks, LocalSync):
    """One process, recording."""


class RecordingDistributedSync(RecordingHooks, DistributedSync):
    """A torchrun rank, recording."""


def _clone(value):
    if isinstance(value, torch.Tensor):
        return value.detach().clone()
    return type(value)(_clone(v) for v in value)


class ConcatEnv:
    """Two GroupJoinEnvs of N envs side by side as one of 2N: the first seeded like rank 0, the second like
    rank 1 (seed + RANK_SEED_STRIDE), so a 1-process run sees exactly the envs of a 2-rank run."""

    def __init__(self, num_envs: int):
        from gj_warp.env import GroupJoinEnv

        self.parts = [GroupJoinEnv(EnvConfig(num_envs=num_envs, num_humans=2, episode_steps=6)) for _ in range(2)]
        self.num_envs, self.device, self.config = 2 * num_envs, self.parts[0].device, self.parts[0].config
        self.single_observation_space = self.parts[0].single_observation_space
        self.single_action_space = self.parts[0].single_action_space

    def reset(self, seed: int):
        results = [part.reset(seed=seed + rank * RANK_SEED_STRIDE) for rank, part in enumerate(self.parts)]
        return torch.cat([obs for obs, _ in results]), {}

    def step(self, actions):
        results = [part.step(chunk) for part, chunk in zip(self.parts, actions.chunk(2))]
        obs, reward, terminated, truncated = (torch.cat([r[i] for r in results]) for i in range(4))
        infos = [r[4] for r in results]
        info = {key: torch.cat([i[key] for i in infos]) for key in
                ("final_obs", "episode_return", "episode_length", "episode_success")}
        info["reward_terms"] = {k: torch.cat([i["reward_terms"][k] for i in infos]) for k in infos[0]["reward_terms"]}
        return obs, reward, terminated, truncated, info

    def state_dict(self) -> dict:
        return {"parts": [env_state_dict(part) for part in self.parts]}

    def load_state_dict(self, state: dict) -> None:
        for part, saved in zip(self.parts, state["parts"]):
            load_env_state(part, saved)


def run_training(out: Path) -> None:
    """The equivalence run (3 iterations, noise table) and a run stopped after 2 iterations then resumed
    beside an uninterrupted one (4 iterations, the trainer's own noise); saves OUT/rank<r>.pt."""
    rank = int(os.environ["RANK"])
    cfg = tiny_config(out / "equivalence", ENVS_PER_RANK, iterations=3, world_size=2, distributed=True)
    sync = RecordingDistributedSync.from_torchrun(cfg)
    sync.check_same_config(cfg)
    with table_noise(offset=rank * ENVS_PER_RANK, width=2 * ENVS_PER_RANK):
        result = train(cfg, sync=sync)
    sync.barrier()  # rank 0 has written its files
    saved = {"records": sync.records, "params": _clone(sync.params), "global_step": result.global_step,
             "last_metrics": result.last_metrics}

    resume_cfg = dict(iterations=4, world_size=2, distributed=True, ppo=dict(num_minibatches=2))
    straight = tiny_config(out / "straight", ENVS_PER_RANK, **resume_cfg)
    sync.records = {}
    train(straight, sync=sync)
    saved["straight_params"] = _clone(sync.params)
    split = tiny_config(out / "split", ENVS_PER_RANK, stop_after_iterations=2, **resume_cfg)
    train(split, sync=sync)
    sync.barrier()  # the checkpoint to resume from is on disk
    train(split.replace(stop_after_iterations=0, resume=split.out), sync=sync)
    saved["resumed_params"] = _clone(sync.params)
    torch.save(saved, out / f"rank{rank}.pt")
    sync.close()


def run_cli(fault: str, args: list[str]) -> None:
    """scripts/train.py ARGS, with GroupJoinEnv.step failing on one rank at its STEP-th call."""
    from gj_warp.env import GroupJoinEnv

    mode, fault_rank, fault_step = fault.split(":")
    if int(os.environ["RANK"]) == int(fault_rank):
        original, calls = GroupJoinEnv.step, [0]

        def step(self, actions):
            calls[0] += 1
            if calls[0] == int(fault_step):
                if mode == "hang":
                    time.sleep(3600)
                raise RuntimeError(f"injected failure at env step {fault_step}")
            return original(self, actions)

        GroupJoinEnv.step = step
    sys.argv = [str(REPO / "scripts" / "train.py"), *args]
    runpy.run_path(sys.argv[0], run_name="__main__")


if __name__ == "__main__":
    faulthandler.enable()  # a rank that dies by a signal (SIGABRT, SIGSEGV) prints every thread's Python stack
    if sys.argv[1] == "train":
        run_training(Path(sys.argv[2]))
    elif sys.argv[1] == "cli":
        run_cli(sys.argv[2], sys.argv[3:])
    else:
        raise SystemExit(f"unknown worker mode {sys.argv[1]!r}; expected 'train' or 'cli'")
