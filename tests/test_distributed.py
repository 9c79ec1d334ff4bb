"""Data-parallel PPO on 2 gloo processes started by torchrun on 127.0.0.1: ranks stay identical, 2 ranks × N
envs match 1 rank × 2N envs, resume is exact, and a crashed or stuck rank ends the job with a clear error."""

import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from distributed_worker import (ENVS_PER_RANK, NUM_STEPS, SEED, ConcatEnv, RecordingLocalSync, table_noise,
                                tiny_config)
from gj_warp.errors import CheckpointError, ConfigError
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.distributed import RANK_SEED_STRIDE, DistributedSync, check_launch
from gj_warp.ppo.run_log import read_metrics, without_timing
from gj_warp.ppo.sync import LocalSync
from gj_warp.ppo.trainer import train

REPO = Path(__file__).resolve().parent.parent
WORKER = Path(__file__).with_name("distributed_worker.py")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def torchrun(*args: str, timeout: float) -> subprocess.CompletedProcess:
    """Two worker processes on this host, their rendezvous and gloo traffic on the loopback interface only."""
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node=2", "--master-addr=127.0.0.1",
               f"--master-port={free_port()}", str(WORKER), *args]
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env, cwd=REPO)


@pytest.fixture(scope="module")
def two_rank_run(tmp_path_factory):
    """The worker's 'train' job: what each rank saw, in rank0.pt and rank1.pt."""
    out = tmp_path_factory.mktemp("two_ranks")
    job = torchrun("train", str(out), timeout=120)
    assert job.returncode == 0, job.stdout + job.stderr
    return out, [torch.load(out / f"rank{r}.pt", weights_only=True) for r in range(2)]


def test_parameters_stay_identical_across_ranks(two_rank_run):
    """After 3 iterations of 2 updates each, both ranks hold bitwise the same parameters (and saw the same
    averaged gradients, normaliser moments and metrics), which moved from the common initial ones."""
    _, ranks = two_rank_run
    for a, b in zip(ranks[0]["params"], ranks[1]["params"]):
        assert torch.equal(a, b)
    for a, b in zip(ranks[0]["records"]["initial_parameters"], ranks[1]["records"]["initial_parameters"]):
        assert torch.equal(a, b)
    moved = [not torch.equal(a, b) for a, b in zip(ranks[0]["params"], ranks[0]["records"]["initial_parameters"])]
    assert all(moved)
    for name in ("gradients", "moments", "statistics", "losses"):
        for a, b in zip(ranks[0]["records"][name], ranks[1]["records"][name]):
            assert torch.equal(a, b), name


def test_two_ranks_match_one_rank_on_twice_the_envs(two_rank_run, tmp_path):
    """A 1-process run on 2N envs (the two ranks' envs side by side, the same action-noise table) sees the same
    first-rollout normaliser moments and episode statistics, the same first gradient, the same iteration-1
    loss metrics, and ends with the same parameters and global step as the 2-rank run on N envs each."""
    _, ranks = two_rank_run
    cfg = tiny_config(tmp_path / "one", 2 * ENVS_PER_RANK, iterations=3)
    sync = RecordingLocalSync()
    with table_noise(offset=0, width=2 * ENVS_PER_RANK):
        result = train(cfg, env=ConcatEnv(ENVS_PER_RANK), sync=sync)
    two = ranks[0]["records"]
    one = sync.records
    for a, b in zip(one["moments"], two["moments"]):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    assert one["moments"][0].item() == 2 * ENVS_PER_RANK * NUM_STEPS
    # [episodes, return, successes, length, reward terms...]: the 6-step episodes end inside the first rollout
    assert one["statistics"][0].item() == 2 * ENVS_PER_RANK
    torch.testing.assert_close(one["statistics"], two["statistics"], rtol=1e-6, atol=1e-6)
    for a, b in zip(one["gradients"], two["gradients"]):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(one["losses"], two["losses"], rtol=1e-4, atol=1e-6)
    for a, b in zip(sync.params, ranks[0]["params"]):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    assert result.global_step == ranks[0]["global_step"] == 3 * 2 * ENVS_PER_RANK * NUM_STEPS


def test_distributed_resume_continues_exactly(two_rank_run):
    """A 2-rank run stopped after 2 iterations and resumed ends with bitwise the parameters and, rank 0's file
    says, the metrics of an uninterrupted one; its checkpoint holds both ranks' own env and RNG states."""
    out, ranks = two_rank_run
    for rank in ranks:
        for a, b in zip(rank["straight_params"], rank["resumed_params"]):
            assert torch.equal(a, b)
    assert len(read_metrics(out / "split")) == 4
    assert without_timing(read_metrics(out / "split")) == without_timing(read_metrics(out / "straight"))
    saved = load_checkpoint(out / "split")
    assert saved["world_size"] == 2 and len(saved["rank_states"]) == 2
    first, second = (state["env"]["state"]["seed"] for state in saved["rank_states"])
    assert first.unique().tolist() == [SEED] and second.unique().tolist() == [SEED + RANK_SEED_STRIDE]


def cli_args(out: Path, *extra: str) -> list[str]:
    return ["quick", "--distributed", "--num-envs", "4", "--episode-steps", "6", "--ppo.num-steps", "8",
            "--ppo.num-minibatches", "1", "--net.hidden", "16", "16", "--total-steps", str(4 * 8 * 2 * 5),
            "--checkpoint-every", "1", "--no-progress", "--out", str(out), *extra]


def test_crashed_rank_ends_the_job_with_its_error(tmp_path):
    """Rank 1 raising in the rollout of iteration 3 ends scripts/train.py's torchrun job with a non-zero code
    and its rank and error named; rank 0's last checkpoint (iteration 1, or 2 if it was written before
    torchrun stopped rank 0) stays loadable."""
    step = 2 * NUM_STEPS + 1  # iteration 2 needed rank 0's collectives, so iteration 1's files are complete
    job = torchrun("cli", f"raise:1:{step}", *cli_args(tmp_path / "run"), timeout=90)
    output = job.stdout + job.stderr
    assert job.returncode != 0, output
    assert "[gj_warp] rank 1/2 (local rank 1" in output
    assert f"RuntimeError: injected failure at env step {step}" in output
    # torchrun's summary names rank 1 as the root cause, with its error
    root_cause = output[output.index("Root Cause (first observed failure)"):]
    assert re.search(r"rank\s*: 1 \(local_rank: 1\)", root_cause) and "injected failure" in root_cause
    assert load_checkpoint(tmp_path / "run")["iteration"] in (1, 2)
    assert [row["iteration"] for row in read_metrics(tmp_path / "run")] in ([1], [1, 2])
    assert json.loads((tmp_path / "run" / "config.json").read_text())["distributed"] is True


def test_stuck_rank_times_out_naming_the_distributed_timeout(tmp_path):
    """Rank 1 hanging in iteration 2 leaves rank 0 waiting in a collective: after --distributed-timeout-s 4 it
    fails with a TrainingError that names the timeout, and the job ends non-zero."""
    job = torchrun("cli", f"hang:1:{NUM_STEPS + 1}", *cli_args(tmp_path / "run", "--distributed-timeout-s", "4"),
                   timeout=90)
    output = job.stdout + job.stderr
    assert job.returncode != 0, output
    assert "[gj_warp] rank 0/2 (local rank 0" in output
    assert ("failed: another process stopped (it crashed, or did not get here within the distributed timeout, "
            "TrainConfig.distributed_timeout_s = 4 s, --distributed-timeout-s)") in output


def test_launch_errors_name_what_is_expected(tmp_path, monkeypatch):
    """--distributed outside torchrun (or train() without the distributed entry), several torchrun workers
    without it, a checkpoint of another world size and a bad timeout are refused, saying what to do."""
    cfg = tiny_config(tmp_path, ENVS_PER_RANK, iterations=1, distributed=True)
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(ConfigError, match=re.escape(
            "TrainConfig.distributed = True needs the environment torchrun gives its workers (missing RANK, "
            "WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT); launch with torchrun --nproc-per-node=G")):
        check_launch(cfg)
    monkeypatch.setenv("WORLD_SIZE", "2")
    with pytest.raises(ConfigError, match=re.escape(
            "launched as one of WORLD_SIZE = 2 torchrun workers but TrainConfig.distributed = False; add --distributed")):
        check_launch(cfg.replace(distributed=False))
    with pytest.raises(CheckpointError, match=re.escape(
            "the checkpoint was written by a distributed run of 2 processes; resume it with torchrun")):
        LocalSync().own_state({"world_size": 2})
    four = DistributedSync(rank=1, world_size=4, local_rank=1, device=torch.device("cpu"), timeout_s=60.0)
    with pytest.raises(CheckpointError, match=re.escape(
            "the checkpoint was written by 2 process(es) and holds the envs and random streams of each; "
            "resume it with as many")):
        four.own_state({"world_size": 2, "rank_states": [{}, {}]})
    assert four.rank_seed(5) == 5 + RANK_SEED_STRIDE and four.rank_seed((1 << 31) - 1) == RANK_SEED_STRIDE - 1
    with pytest.raises(ConfigError, match=re.escape(
            "TrainConfig.distributed = True trains under torchrun through gj_warp.ppo.distributed.train_distributed")):
        train(cfg)
    with pytest.raises(ConfigError, match=re.escape(
            "TrainConfig.distributed_timeout_s = 0.5 is out of range; allowed: [1, 86400]")):
        cfg.replace(distributed_timeout_s=0.5)
