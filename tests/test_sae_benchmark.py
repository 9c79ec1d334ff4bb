"""The SAE benchmark runs at a tiny size and returns one row per variant plus the training row."""

import pytest
import torch

from gj_warp.benchmarks.sae import Config, run
from gj_warp.results import cpu_model


def test_benchmark_rows_on_the_cpu():
    """On the CPU: plain, folded and space-to-depth fp32 and bf16, and transform encoder rows, and one training row."""
    threads = torch.get_num_threads()
    try:
        rows = run(Config(batch_sizes=[4], train_batch=2, image_size=24, min_seconds=0.0, num_threads=1))
        capability = torch.backends.cpu.get_cpu_capability()
    finally:
        torch.set_num_threads(threads)
    assert [(r["measure"], r["variant"]) for r in rows] == [
        ("encode", "plain eval"), ("encode", "folded channels-last"), ("encode", "folded channels-last"),
        ("encode", "folded space-to-depth"), ("encode", "folded space-to-depth"), ("encode", "transform (uint8 obs)"),
        ("train", "Adam step, SPEC §7 loss"),
    ]
    assert all(r["images/s"] > 0 and r["device"] == f"{cpu_model()} ({capability}), 1 torch threads" for r in rows)
    assert rows[-1]["images/s"] == pytest.approx(rows[-1]["triplets/s"] * 3, rel=1e-12)  # 3 frames a triplet


def test_explore_rows_time_the_direct_variants_and_check_their_features():
    """--explore adds space-to-depth and direct uint8-NHWC (3, 4, 8 channels) rows whose features match folded bf16's;
    the transform's are folded bf16's exactly."""
    threads = torch.get_num_threads()
    try:
        rows = run(Config(batch_sizes=[4], train_batch=0, image_size=24, min_seconds=0.0, num_threads=1, explore=True))
    finally:
        torch.set_num_threads(threads)
    direct = [r for r in rows if r["variant"].startswith("direct")]
    assert [r["variant"] for r in direct] == [f"direct on uint8 NHWC, {c} input channels" for c in (3, 4, 8)]
    # bf16 rounding of the inputs and weights only: a wrong layout or padding moves the points by ~0.1-1
    assert all(r["max abs diff vs folded bf16"] < 5e-3 for r in direct)
    blocked = [r for r in rows if r["variant"] == "folded space-to-depth" and r["precision"] == "bf16"]
    assert len(blocked) == 1 and blocked[0]["max abs diff vs folded bf16"] < 5e-3
    transform = [r for r in rows if r["variant"].startswith("transform")]
    assert [r["max abs diff vs folded bf16"] for r in transform] == [0.0]  # no fused row: the CPU
    assert all(r["max abs diff vs folded bf16"] == "" for r in rows if r not in direct + blocked + transform)
