"""The SAE benchmark runs at a tiny size and returns one row per variant plus the training row."""

import pytest
import torch

from gj_warp.benchmarks.sae import Config, run


def test_benchmark_rows_on_the_cpu():
    """On the CPU: plain, folded fp32 and bf16, and transform encoder rows per batch size, and one training row."""
    threads = torch.get_num_threads()
    try:
        rows = run(Config(batch_sizes=[4], train_batch=2, image_size=24, min_seconds=0.0, num_threads=1))
    finally:
        torch.set_num_threads(threads)
    assert [(r["measure"], r["variant"]) for r in rows] == [
        ("encode", "plain eval"), ("encode", "folded channels-last"), ("encode", "folded channels-last"),
        ("encode", "transform (uint8 obs)"),
        ("train", "Adam step, SPEC §7 loss"),
    ]
    assert all(r["images/s"] > 0 and r["device"].startswith("cpu") for r in rows)
    assert rows[-1]["images/s"] == pytest.approx(rows[-1]["triplets/s"] * 3, rel=1e-12)  # 3 frames a triplet
