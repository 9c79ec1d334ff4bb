"""The PPO-update benchmark at a tiny size: its rows, that its update trains in both precisions, its refusals."""

import dataclasses
import re

import pytest
import torch

from gj_warp.benchmarks.train import preset_at
from gj_warp.benchmarks.update import Config, _iteration, run
from gj_warp.errors import ConfigError
from gj_warp.ppo.networks import Agent


def test_rows_per_preset_and_precision():
    """A row per precision with the iteration's epochs x minibatches x size, a time, and no GPU time on the CPU."""
    rows = run(Config(presets=["quick@8"], iterations=1))
    assert [(r["preset"], r["precision"]) for r in rows] == [("quick@8", "float32"), ("quick@8", "bf16")]
    quick = preset_at("quick@8")
    samples = 8 * quick.ppo.num_steps
    minibatches = quick.ppo.num_minibatches
    assert all(r["samples"] == samples for r in rows)
    assert all(r["minibatches"] == f"{quick.ppo.update_epochs} x {minibatches} x {samples // minibatches}" for r in rows)
    assert all(r["s/iteration"] > 0 and r["GPU s/iteration"] == "" for r in rows)
    assert run(Config(presets=["quick@8"], num_minibatches=2, precisions=["float32"]))[0]["minibatches"].endswith(
        f"x 2 x {samples // 2}")


def test_the_update_moves_the_weights_and_bf16_moves_them_differently():
    """One iteration changes the networks; with bf16 networks it lands near, but not on, the float32 weights."""
    quick = preset_at("quick@8")
    torch.manual_seed(3)
    n, dim = 128, 12
    batch = {"inputs": torch.randn(n, dim), "actions": torch.randn(n, 2).clamp(-1, 1), "logprobs": torch.randn(n) - 2,
             "advantages": torch.randn(n), "values": torch.randn(n), "returns": torch.randn(n)}

    def updated(bf16: bool) -> torch.Tensor:
        torch.manual_seed(0)
        agent = Agent(dim, 2, dataclasses.replace(quick.net, networks_bf16=bf16))
        before = torch.nn.utils.parameters_to_vector(agent.parameters()).detach().clone()
        optimizer = torch.optim.Adam(agent.parameters(), lr=1e-3)
        _iteration(agent, optimizer, batch, quick, 4, torch.Generator().manual_seed(0))
        return before, torch.nn.utils.parameters_to_vector(agent.parameters()).detach()

    before, fp32 = updated(False)
    before_bf16, bf16 = updated(True)
    assert torch.equal(before, before_bf16)
    step = (fp32 - before).norm()
    assert step > 0
    assert 0 < (bf16 - fp32).norm() < 0.5 * step


def test_refusals_name_what_was_expected():
    """A recurrent preset, minibatches that do not divide the samples and an unknown precision are refused."""
    with pytest.raises(ConfigError, match=re.escape("bench.py update measures feed-forward presets; 'vector-lstm@8' "
                                                    "is recurrent")):
        run(Config(presets=["vector-lstm@8"]))
    with pytest.raises(ConfigError, match=re.escape("--num-minibatches = 7 does not divide quick@8's 256 samples")):
        run(Config(presets=["quick@8"], num_minibatches=7))
    with pytest.raises(ConfigError, match=re.escape("--precisions = ['fp8']; allowed: one or more of float32, bf16")):
        Config(precisions=["fp8"])
