"""Data-parallel PPO over the processes of a torchrun job: NCCL on CUDA (one GPU per process), gloo on the CPU.

    torchrun --nproc-per-node=G scripts/train.py PRESET --distributed [--num-envs N ...]      # one host
    torchrun --nnodes=H --node-rank=h --nproc-per-node=G --rdzv-backend c10d \\
             --rdzv-endpoint HOST:PORT scripts/train.py PRESET --distributed ...            # H hosts

Every process runs ``num_envs`` envs of its own (seeds offset by RANK_SEED_STRIDE per rank, so no two
ranks share an env stream or an action-noise stream) and the same trainer. The trainer meets the other
ranks through the hooks of ``sync.py``, and DistributedSync answers them with collectives:

- start: the configs are compared, parameters are broadcast from rank 0;
- every minibatch: the gradients are averaged (one all-reduce of one flat buffer the ``.grad`` tensors are
  views of), and advantages are normalised with the mean and std of the global minibatch;
- every iteration: the observation normaliser's moments (count, Σx, Σx², float64) are summed, so every
  rank folds in the same global batch; episode statistics are summed and loss metrics averaged for the
  log; the ranks agree on whether to stop (a time limit is read on each rank's own clock);
- every checkpoint: rank 0 gathers each rank's RNG, env and rollout-carry state and writes them all.

So with W ranks one iteration is one PPO iteration on W·num_envs envs (``total_steps`` counts the steps of
every rank), and ranks stay identical. Only rank 0 writes files (checkpoint, metrics, plots, MCAP logs).

A failing rank prints its error with its rank and exits at once (exit code 1), so torchrun stops the
others; a rank left waiting in a collective longer than ``TrainConfig.distributed_timeout_s`` fails with
a TrainingError that names that timeout (gloo raises it; with NCCL, PyTorch's watchdog aborts the process
after the same timeout and prints its own "collective operation timeout" line).
"""

from __future__ import annotations

import datetime
import json
import os
import socket
import sys
import time
import traceback
from typing import Callable

import torch
import torch.distributed as dist

from gj_warp.errors import CheckpointError, ConfigError, TrainingError
from gj_warp.ppo.checkpoint import map_tensors
from gj_warp.ppo.config import TrainConfig, config_to_dict
from gj_warp.ppo.sync import RANK_SEED_STRIDE, LocalSync  # noqa: F401  (re-exported: the seed offset of a rank)
from gj_warp.ppo.outcome import TrainResult
from gj_warp.ppo.trainer import train

TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")
LAUNCH_HINT = "torchrun --nproc-per-node=G scripts/train.py PRESET --distributed ..."


def torchrun_world_size() -> int:
    """WORLD_SIZE as torchrun sets it (1 outside torchrun)."""
    return int(os.environ.get("WORLD_SIZE", "1"))


def is_main_process() -> bool:
    """Whether this is rank 0 (or not a torchrun worker at all): the process that prints and records."""
    return int(os.environ.get("RANK", "0")) == 0


def check_launch(cfg: TrainConfig) -> None:
    """ConfigError for a launch that would go wrong: --distributed outside torchrun, or several torchrun
    workers without --distributed (each would train alone and overwrite the others' files)."""
    if cfg.distributed:
        missing = [name for name in TORCHRUN_VARIABLES if name not in os.environ]
        if missing:
            raise ConfigError(f"TrainConfig.distributed = True needs the environment torchrun gives its workers "
                              f"(missing {', '.join(missing)}); launch with {LAUNCH_HINT}")
    elif torchrun_world_size() > 1:
        raise ConfigError(f"launched as one of WORLD_SIZE = {torchrun_world_size()} torchrun workers but "
                          f"TrainConfig.distributed = False; add --distributed ({LAUNCH_HINT})")


def _to_cpu(value):
    """A copy of nested dicts/lists/tuples with every tensor on the CPU (what rank 0 can unpickle safely)."""
    return map_tensors(value, lambda t: t.detach().cpu())


PEER_FAILURE_GRACE_S = 2.0
"""How long a rank whose collective failed waits before it hands its error to torchrun (see report_failure)."""


class DistributedSync(LocalSync):
    """The trainer's hooks answered with torch.distributed collectives over the default process group."""

    def __init__(self, rank: int, world_size: int, local_rank: int, device: torch.device, timeout_s: float):
        self.rank, self.world_size, self.local_rank = rank, world_size, local_rank
        self.device, self.timeout_s = device, timeout_s
        self._grad_buffer: torch.Tensor | None = None
        self._grad_pointers: list[int] = []
        self.collective_failed = False
        """Set when a collective failed: most often because another rank stopped first."""

    @classmethod
    def from_torchrun(cls, cfg: TrainConfig) -> "DistributedSync":
        """Join the job torchrun started: NCCL on cuda:LOCAL_RANK when cfg.device is CUDA, gloo on the CPU."""
        check_launch(cfg)
        rank, world_size = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
        local_rank = int(os.environ["LOCAL_RANK"])
        device = cls._rank_device(cfg.device, local_rank)
        backend = "nccl" if device.type == "cuda" else "gloo"
        if device.type == "cuda":
            torch.cuda.set_device(device)
        try:
            dist.init_process_group(backend, timeout=datetime.timedelta(seconds=cfg.distributed_timeout_s),
                                    device_id=device if device.type == "cuda" else None)
        except RuntimeError as err:
            raise TrainingError(f"rank {rank}/{world_size}: joining the job at {os.environ['MASTER_ADDR']}:"
                                f"{os.environ['MASTER_PORT']} ({backend}) failed: {err}") from err
        if rank == 0:
            print(f"gj_warp distributed: {world_size} processes ({backend}), {cfg.env.num_envs} envs each, "
                  f"collective timeout {cfg.distributed_timeout_s:g} s", file=sys.stderr, flush=True)
        return cls(rank, world_size, local_rank, device, cfg.distributed_timeout_s)

    @staticmethod
    def _rank_device(requested: str, local_rank: int) -> torch.device:
        device = torch.device(requested)
        if device.type != "cuda":
            return device
        if not torch.cuda.is_available():
            raise ConfigError(f"TrainConfig.device = {requested!r} but CUDA is not available here; use --device cpu")
        if device.index is not None and device.index != local_rank:
            raise ConfigError(f"TrainConfig.device = {requested!r} is not allowed with --distributed: each process "
                              f"takes cuda:LOCAL_RANK (here cuda:{local_rank}); pass --device cuda")
        # a host that shows each process only its own GPU (CUDA_VISIBLE_DEVICES per process) has one device
        count = torch.cuda.device_count()
        index = 0 if count == 1 else local_rank
        if index >= count:
            raise ConfigError(f"LOCAL_RANK = {local_rank} but this host shows {count} CUDA devices; "
                              f"--nproc-per-node must not exceed the GPUs of a host")
        return torch.device("cuda", index)

    # ---- the hooks of LocalSync

    def torch_device(self, requested: str) -> torch.device:
        return self.device

    def broadcast_parameters(self, params: list[torch.Tensor]) -> None:
        flat = torch.cat([p.detach().reshape(-1) for p in params])
        self._collective("broadcasting the parameters from rank 0", dist.broadcast, flat, src=0)
        with torch.no_grad():
            for param, chunk in zip(params, flat.split([p.numel() for p in params])):
                param.copy_(chunk.view_as(param))

    def gradients(self, params: list[torch.Tensor]) -> None:
        if self._grad_buffer is None or any(p.grad is None or p.grad.data_ptr() != ptr
                                            for p, ptr in zip(params, self._grad_pointers)):
            self._bind_gradients(params)
        self._collective("the all-reduce of gradients", dist.all_reduce, self._grad_buffer)
        self._grad_buffer.div_(self.world_size)

    def _bind_gradients(self, params: list[torch.Tensor]) -> None:
        """Make every .grad a view of one flat buffer, so one all-reduce covers them all. Backward adds into
        an existing .grad in place and the trainer zeroes with set_to_none=False, so the views stay bound."""
        if len({(p.dtype, p.device) for p in params}) != 1:
            raise TrainingError("distributed training needs every parameter on one device with one dtype; got "
                                + ", ".join(sorted({f"{p.dtype} on {p.device}" for p in params})))
        buffer = torch.zeros(sum(p.numel() for p in params), dtype=params[0].dtype, device=params[0].device)
        for param, view in zip(params, buffer.split([p.numel() for p in params])):
            view = view.view_as(param)
            if param.grad is not None:
                view.copy_(param.grad)
            param.grad = view
        self._grad_buffer = buffer
        self._grad_pointers = [p.grad.data_ptr() for p in params]

    def normalize_advantages(self, advantages: torch.Tensor) -> torch.Tensor:
        # every rank's minibatch has the same size, so the global count is known on the host
        count = advantages.numel() * self.world_size
        wide = advantages.double()
        sums = torch.stack([wide.sum(), (wide * wide).sum()])
        self._collective("the all-reduce of advantage statistics", dist.all_reduce, sums)
        mean = sums[0] / count
        var = (sums[1] - count * mean * mean).clamp_(min=0.0) / max(count - 1, 1)  # unbiased, as torch.std
        return (advantages - mean.float()) / (var.sqrt().float() + 1e-8)

    def moments(self, count: torch.Tensor, total: torch.Tensor, total_sq: torch.Tensor):
        # Sums of (count, Σx, Σx²) are what Chan et al.'s parallel formula combines: the merged M2 is
        # Σx² − n·mean², so summing them over ranks and merging once equals merging the ranks one by one.
        packed = torch.cat([count.reshape(1).double(), total.double(), total_sq.double()])
        self._collective("the all-reduce of observation-normaliser moments", dist.all_reduce, packed)
        dim = total.numel()
        return packed[0], packed[1:1 + dim], packed[1 + dim:]

    def statistics(self, stats: torch.Tensor) -> torch.Tensor:
        stats = stats.clone()
        self._collective("the all-reduce of episode statistics", dist.all_reduce, stats)
        return stats

    def average(self, values: torch.Tensor) -> torch.Tensor:
        values = values.clone()
        self._collective("the all-reduce of loss metrics", dist.all_reduce, values)
        return values / self.world_size

    def any_rank(self, flag: bool) -> bool:
        flags = torch.tensor([1.0 if flag else 0.0], device=self.device)
        self._collective("agreeing on when to stop", dist.all_reduce, flags, op=dist.ReduceOp.MAX)
        return bool(flags.item())

    def gather_rank_states(self, rank_state: Callable[[], dict]) -> dict:
        state = _to_cpu(rank_state())
        gathered = [None] * self.world_size if self.is_main else None
        self._collective("gathering every rank's state for the checkpoint", dist.gather_object, state, gathered, dst=0)
        return {"world_size": self.world_size, "rank_states": gathered} if self.is_main else {}

    def own_state(self, saved: dict) -> dict:
        written_by = saved.get("world_size", 1)
        if written_by != self.world_size or "rank_states" not in saved:
            raise CheckpointError(f"the checkpoint was written by {written_by} process(es) and holds the envs and "
                                  f"random streams of each; resume it with as many ({LAUNCH_HINT} --resume DIR), "
                                  f"not {self.world_size}")
        state = dict(saved["rank_states"][self.rank])
        # load_checkpoint maps every tensor to the training device, but generator states are CPU byte tensors
        state["rng"] = {k: _to_cpu(v) if k in ("torch", "generator", "cuda") else v for k, v in state["rng"].items()}
        return state

    # ---- set-up, failure and teardown

    def check_same_config(self, cfg: TrainConfig) -> None:
        """ConfigError unless every rank was started with the same config (a mistyped flag on one host
        would otherwise train diverging copies)."""
        mine = json.dumps(config_to_dict(cfg), sort_keys=True)
        everyone = [None] * self.world_size
        self._collective("comparing the ranks' configs", dist.all_gather_object, everyone, mine)
        reference = json.loads(everyone[0])
        for rank, text in enumerate(everyone):
            if text != everyone[0]:
                theirs = json.loads(text)
                differ = sorted(k for k in reference if reference[k] != theirs.get(k))
                raise ConfigError(f"rank {rank} was started with a different config from rank 0 "
                                  f"(fields {', '.join(differ)}); start every rank with the same arguments")

    def _collective(self, what: str, collective, *args, **kwargs):
        try:
            return collective(*args, **kwargs)
        except RuntimeError as err:
            self.collective_failed = True
            raise TrainingError(
                f"rank {self.rank}/{self.world_size}: {what} failed: another process stopped (it crashed, or did "
                f"not get here within the distributed timeout, TrainConfig.distributed_timeout_s = "
                f"{self.timeout_s:g} s, --distributed-timeout-s); {type(err).__name__}: {err}") from err

    def report_failure(self, err: BaseException) -> None:
        """Print the error with this rank's name, and hand it to torchrun's failure summary.

        torchrun names as root cause the failure with the earliest timestamp in whole seconds, the lower rank on
        a tie, so a rank that fails within the same second because the crashed one closed its connections
        would be named instead (5 of 12 runs of the 2-rank crash test here). A rank whose collective failed
        therefore waits PEER_FAILURE_GRACE_S before recording: if another rank failed first, torchrun (polling
        every 0.1 s) sees that one exit alone and stops this one; if none did (a peer hangs), this error is the
        first one and is recorded after the wait.
        """
        where = f"rank {self.rank}/{self.world_size} (local rank {self.local_rank} on {socket.gethostname()})"
        text = "".join(traceback.format_exception(type(err), err, err.__traceback__))
        sys.stderr.write(f"{text}[gj_warp] {where} failed: {type(err).__name__}: {err}\n")
        sys.stderr.flush()
        sys.stdout.flush()
        if self.collective_failed:
            time.sleep(PEER_FAILURE_GRACE_S)
        try:
            from torch.distributed.elastic.multiprocessing.errors import ErrorHandler

            ErrorHandler().record_exception(err)  # writes TORCHELASTIC_ERROR_FILE when torchrun set one
        except Exception:  # the summary is a courtesy; the exit code is what ends the job
            pass

    def barrier(self) -> None:
        """Wait for every rank (so that rank 0's last checkpoint is on disk when any rank goes on)."""
        self._collective("waiting for every rank at the end", dist.barrier)

    def close(self) -> None:
        """Leave the process group (after a successful run), every rank at the same moment."""
        if dist.is_initialized():
            # Without this a rank tore its connections down while another still worked (rank 0 writing its
            # last checkpoint), closing that rank's gloo pairs under it. Once in CI such a job (the 2-rank test
            # worker, whose ranks left at different moments) ended with one rank's SIGABRT, "terminate called
            # without an active exception"; not reproduced in 33 runs here. Leaving together closes the window.
            self.barrier()
            dist.destroy_process_group()


def train_distributed(cfg: TrainConfig, env=None, exit_on_failure: bool = True) -> TrainResult:
    """Run this process's share of a data-parallel training job started by torchrun; returns its TrainResult
    (the same on every rank, except the timings). With ``exit_on_failure`` a rank that fails after joining
    the job prints its error and leaves with os._exit(1) instead of raising: the communicator's teardown
    could otherwise keep a failed process alive, and torchrun stops the others only once it exits."""
    sync = DistributedSync.from_torchrun(cfg)
    try:
        sync.check_same_config(cfg)
        per_iteration = cfg.batch_size * sync.world_size
        if cfg.total_steps < per_iteration:
            raise ConfigError(f"TrainConfig.total_steps = {cfg.total_steps} is less than one iteration of the "
                              f"{sync.world_size} processes (num_envs·num_steps·processes = {per_iteration}); "
                              f"allowed: >= {per_iteration}")
        result = train(cfg, env=env, sync=sync)
        sync.close()  # after a barrier: rank 0's last checkpoint is on disk when any rank leaves
    except BaseException as err:
        sync.report_failure(err)
        if exit_on_failure:
            os._exit(1)
        raise
    return result
