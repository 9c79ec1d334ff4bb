"""NetConfig.networks_bf16: the policy's and value network's hidden layers under bf16 autocast, the rest float32."""

import dataclasses

import pytest
import torch

from gj_warp.errors import ConfigError
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.config import NetConfig
from gj_warp.ppo.networks import Agent, Stream
from gj_warp.ppo.presets import preset
from gj_warp.ppo.run_log import read_metrics
from gj_warp.ppo.trainer import train


def one_unit_stream(bf16: bool) -> Stream:
    """input 1 -> one tanh unit of weight 1 + 2^-10 (not a bf16 number: it rounds to 1) -> a head of weight 1."""
    stream = Stream(1, 0, 1, 1.0, NetConfig(hidden=(1,), bias=False, networks_bf16=bf16))
    with torch.no_grad():
        stream.body[0].weight.fill_(1.0 + 2.0**-10)
        stream.head.weight.fill_(1.0)
        stream.head.bias.zero_()
    return stream


def test_the_hidden_layers_round_to_bf16_and_the_head_does_not():
    """Hand-worked: on x = 1 the float32 unit gives tanh(1 + 2^-10); in bf16 its weight rounds to 1 and tanh(1) =
    0.76159 to the bf16 0.76171875 (195 / 256), which the float32 head passes on exactly, as float32."""
    x = torch.ones(1, 1)
    plain, _ = one_unit_stream(False).step(x, None)
    rounded, _ = one_unit_stream(True).step(x, None)
    assert plain.dtype == rounded.dtype == torch.float32
    assert plain.item() == pytest.approx(0.7620040, abs=1e-6)  # tanh(1.0009765625)
    assert rounded.item() == 195 / 256


def test_bf16_networks_train_their_float32_weights():
    """An Agent of camera_speed shape with networks_bf16: float32 heads, values and gradients, the hidden layers'
    activations bf16 (seen by a hook), outputs within bf16's rounding of the float32 agent's."""
    net = NetConfig(hidden=(32, 32), speed_hidden=(8,))
    torch.manual_seed(0)
    plain = Agent(10, 2, net, speed_dim=2)
    fast = Agent(10, 2, dataclasses.replace(net, networks_bf16=True), speed_dim=2)
    fast.load_state_dict(plain.state_dict())
    seen = []
    fast.value.body[0].register_forward_hook(lambda module, args, out: seen.append(out.dtype))
    x = torch.randn(64, 10)
    values = [agent.value.step(x, None)[0] for agent in (plain, fast)]
    assert seen == [torch.bfloat16] and values[1].dtype == torch.float32
    torch.testing.assert_close(values[1], values[0], rtol=0.0, atol=5e-2)
    assert not torch.equal(values[1], values[0])
    values[1].sum().backward()
    assert all(p.grad is None or p.grad.dtype == torch.float32 for p in fast.parameters())
    assert fast.value.body[0].weight.grad.abs().sum() > 0


def test_networks_bf16_must_be_a_bool():
    """A non-bool networks_bf16 is refused with the field's name."""
    with pytest.raises(ConfigError) as err:
        NetConfig(networks_bf16="yes")
    assert str(err.value) == "NetConfig.networks_bf16 must be a bool, got 'yes'"


def test_quick_trains_with_bf16_networks(tmp_path):
    """quick at 8 envs for 2 iterations with networks_bf16 (on this CPU as on CUDA): finite losses, float32 weights
    saved, and not the float32 run's weights (the option is not a no-op); the config round-trips the checkpoint."""
    base = preset("quick")
    runs = {}
    for bf16 in (False, True):
        cfg = base.replace(env=base.env.replace(num_envs=8), net=dataclasses.replace(base.net, networks_bf16=bf16),
                           total_steps=2 * 8 * base.ppo.num_steps, out=str(tmp_path / str(bf16)), progress=False,
                           best_every=0)
        result = train(cfg)
        runs[bf16] = load_checkpoint(result.run_dir)
        assert all(torch.isfinite(torch.tensor(row["v_loss"])) for row in read_metrics(result.run_dir))
    assert runs[True]["config"].net.networks_bf16 and not runs[False]["config"].net.networks_bf16
    weights = runs[True]["agent"]
    assert all(t.dtype == torch.float32 for t in weights.values())
    assert any(not torch.equal(t, runs[False]["agent"][name]) for name, t in weights.items())
