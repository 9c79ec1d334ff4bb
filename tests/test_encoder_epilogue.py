"""The eager bf16 encoder's fused epilogue (gj_warp/sae/epilogue.py): where it runs, its checks, and on CUDA that each
kernel, the encoder and a camera preset's training give ATen's bits."""

import dataclasses
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.errors import ConfigError, StateError
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.config import NetConfig
from gj_warp.ppo.presets import preset
from gj_warp.ppo.run_log import read_metrics, without_timing
from gj_warp.ppo.trainer import train
from gj_warp.sae import SAEV, ConvAE, FrozenEncoder, InferenceEncoder, load_pretrained
from gj_warp.sae import epilogue
from gj_warp.sae.epilogue import Check, available, bias_elu_, bias_to_planes, check, every_bf16, same_bits
from gj_warp.sae.spatial import spatial_keypoints
from gj_warp.sae.transform import images_to_bf16_network, images_to_network

from test_rollout_graph import assert_same_runs

needs_triton = pytest.mark.skipif(not available(torch.device("cuda")), reason="needs CUDA and Triton")
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.mark.parametrize("device", DEVICES)
def test_frames_become_the_bf16_of_the_float_network_input(device):
    """Every uint8 value: images_to_bf16_network gives images_to_network's float32 value cast to bf16, bit for bit
    (255 -> 1.0, 128 -> 0.50390625 = bf16(128/255)), channels-last, on this device's division kernel."""
    frames = torch.arange(256, dtype=torch.int32).to(torch.uint8).reshape(1, 16, 16, 1).expand(2, 16, 16, 3)
    frames = frames.contiguous().to(device)
    direct = images_to_bf16_network(frames)
    assert direct.dtype == torch.bfloat16 and direct.is_contiguous(memory_format=torch.channels_last)
    assert same_bits(direct, images_to_network(frames).to(torch.bfloat16))
    assert direct[0, 0, 15, 15].item() == 1.0 and direct[0, 2, 8, 0].item() == 0.50390625


def test_same_bits_tells_zeros_apart_and_matches_nans():
    """same_bits: +0 and -0 differ, one ulp differs (1 against 1 + 2^-7 in bf16), a NaN matches a NaN of another
    payload, and a dtype or shape change differs."""
    a = torch.tensor([0.0, 1.0, float("nan")], dtype=torch.bfloat16)
    assert same_bits(a, a.clone())
    assert not same_bits(a, torch.tensor([-0.0, 1.0, float("nan")], dtype=torch.bfloat16))
    assert not same_bits(a, torch.tensor([0.0, 1.0078125, float("nan")], dtype=torch.bfloat16))
    other_nan = a.clone()
    other_nan.view(torch.int16)[2] = 0x7FC1
    assert torch.isnan(other_nan[2]) and same_bits(a, other_nan)
    assert not same_bits(a, a.float()) and not same_bits(a, a[:2])


def test_every_bf16_holds_each_bit_pattern_once():
    """every_bf16: 65,536 distinct patterns, +0, -0, ±inf and the largest bf16 (3.3895e38) among them, channels-last."""
    values = every_bf16(torch.device("cpu"))
    assert values.shape == (1, 1, 256, 256) and values.is_contiguous(memory_format=torch.channels_last)
    bits = values.reshape(-1).view(torch.int16)
    assert torch.unique(bits).numel() == 1 << 16
    flat = values.reshape(-1).float()
    assert {0x0000, -0x8000} <= set(bits.tolist()) and torch.isinf(flat).sum() == 2
    assert flat[torch.isfinite(flat)].max().item() == pytest.approx(3.3895e38, rel=1e-4)


def test_a_temperature_of_one_skips_the_division_and_nothing_else():
    """spatial_keypoints with the float 1.0 (no division) gives the bits of dividing by a tensor 1.0."""
    maps = torch.randn(2, 4, 9, 7, generator=torch.Generator().manual_seed(1)).contiguous(memory_format=torch.channels_last)
    assert torch.equal(spatial_keypoints(maps, 1.0), spatial_keypoints(maps, torch.tensor(1.0)))


def test_the_fused_epilogue_runs_only_eager_bf16_on_cuda():
    """On by default; on the CPU a bf16 FrozenEncoder keeps ATen's ops and forward_fused refuses; a float32 or compiled
    encoder never fuses, nor one asked not to; NetConfig.encoder_fused_epilogue must be a bool."""
    torch.manual_seed(0)
    model = SAEV().eval()
    assert not FrozenEncoder(model, "cpu", bf16=True).fused_epilogue
    assert not available(torch.device("cpu"))
    encoder = InferenceEncoder(model, bf16=True)
    with pytest.raises(ConfigError, match=re.escape(
            "InferenceEncoder.forward_fused needs a bf16 encoder and bf16 CUDA images of shape (B, 3, 96, 96); got a "
            "bf16 encoder and (2, 3, 96, 96) torch.bfloat16 on cpu")):
        encoder.forward_fused(torch.zeros(2, 3, 96, 96, dtype=torch.bfloat16))
    if torch.cuda.is_available():
        assert not FrozenEncoder(model, "cuda").fused_epilogue  # float32
        assert not FrozenEncoder(model, "cuda", bf16=True, compile=True).fused_epilogue
        assert not FrozenEncoder(model, "cuda", bf16=True, fused_epilogue=False).fused_epilogue
        assert FrozenEncoder(model, "cuda", bf16=True).fused_epilogue == available(torch.device("cuda"))
    assert NetConfig().encoder_fused_epilogue
    with pytest.raises(ConfigError, match=re.escape("NetConfig.encoder_fused_epilogue must be a bool, got 'yes'")):
        NetConfig(encoder_fused_epilogue="yes")


def test_the_kernels_refuse_maps_they_cannot_read():
    """bias_elu_ and bias_to_planes name what they need: a channels-last bf16 CUDA map and a (C,) bf16 bias."""
    with pytest.raises(StateError, match=re.escape(
            "the fused epilogue needs a channels-last bf16 CUDA map (B, C, H, W); got (1, 4, 3, 3) torch.float32 on cpu")):
        bias_elu_(torch.zeros(1, 4, 3, 3), torch.zeros(4, dtype=torch.bfloat16))
    if torch.cuda.is_available():
        maps = torch.zeros(1, 4, 3, 3, dtype=torch.bfloat16, device="cuda").contiguous(memory_format=torch.channels_last)
        with pytest.raises(StateError, match=re.escape(
                "the fused epilogue needs a bf16 bias of shape (4,) on cuda:0; got (3,) torch.bfloat16 on cuda:0")):
            bias_elu_(maps, torch.zeros(3, dtype=torch.bfloat16, device="cuda"))
        with pytest.raises(StateError, match=re.escape("bias_to_planes needs a power-of-two channel count; got 3")):
            bias_to_planes(maps[:, :3].contiguous(memory_format=torch.channels_last),
                           torch.zeros(3, dtype=torch.bfloat16, device="cuda"))


def random_maps(batch: int, channels: int, side: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A channels-last bf16 CUDA map of convolution-like values (some large, many near zero) and a bf16 bias."""
    generator = torch.Generator(device="cpu").manual_seed(seed)
    values = torch.randn(batch, channels, side, side, generator=generator) * torch.rand(batch, channels, 1, 1,
                                                                                         generator=generator) * 4
    bias = torch.randn(channels, generator=generator)
    return (values.to(torch.bfloat16).cuda().contiguous(memory_format=torch.channels_last),
            bias.to(torch.bfloat16).cuda())


def aten_launch(maps, bias, elu):
    """The bias-and-ELU kernel's launch as ATen computes it (what the kernel must match)."""
    added = maps + bias.view(1, -1, 1, 1)
    maps.copy_(F.elu(added) if elu else added)


def test_the_device_check_falls_back_to_aten_where_the_kernels_fail_or_differ(monkeypatch):
    """The once-per-device check, its launches stood in for on the CPU: ATen's own ops pass both parts; a launch that
    raises, or adds nothing, leaves the encoder on ATen's ops with a warning saying why; a wrong ELU alone keeps the
    fused add and ATen's ELU."""
    run = epilogue._check.__wrapped__
    monkeypatch.setattr(epilogue, "bias_to_planes", lambda maps, bias: (maps + bias.view(1, -1, 1, 1)).float().contiguous())
    monkeypatch.setattr(epilogue, "_launch_bias_elu", aten_launch)
    assert run("cpu") == Check(True, True)
    monkeypatch.setattr(epilogue, "_launch_bias_elu", lambda maps, bias, elu: aten_launch(maps, bias, False))
    assert run("cpu") == Check(True, False)
    monkeypatch.setattr(epilogue, "_launch_bias_elu", lambda maps, bias, elu: None)
    with pytest.warns(RuntimeWarning, match=re.escape("gj_warp's fused encoder epilogue does not add the bias as ATen "
                                                      "does on cpu; the frozen encoder runs ATen's ops instead")):
        assert run("cpu") == Check(False, False)

    def fails(maps, bias, elu):
        raise RuntimeError("no kernel image")

    monkeypatch.setattr(epilogue, "_launch_bias_elu", fails)
    with pytest.warns(RuntimeWarning, match=re.escape("gj_warp's fused encoder epilogue failed on cpu (RuntimeError: no "
                                                      "kernel image); the frozen encoder runs ATen's ops instead")):
        assert run("cpu") == Check(False, False)


@needs_triton
def test_the_kernels_give_atens_bits_on_this_gpu():
    """On this GPU the check passes whole: the bias add and the planes on random maps, and the kernel's ELU
    (libdevice's expm1) for all 65,536 bf16 values, so the fused path fuses the ELU too."""
    assert check(torch.device("cuda")) == Check(True, True)


@needs_triton
@pytest.mark.parametrize("channels", [64, 32, 16, 3])
def test_bias_and_elu_in_one_pass_are_atens(channels):
    """bias_elu_ on a (5, C, 33, 31) map equals ATen's F.elu(maps + bias) and maps + bias, bit for bit, in place."""
    maps, bias = random_maps(5, channels, 33, seed=channels)
    maps = maps[..., :31].contiguous(memory_format=torch.channels_last)
    for elu in (True, False):
        want = F.elu(maps + bias.view(1, -1, 1, 1)) if elu else maps + bias.view(1, -1, 1, 1)
        fused = maps.clone()
        assert bias_elu_(fused, bias, elu=elu).data_ptr() == fused.data_ptr()
        assert same_bits(fused, want.contiguous(memory_format=torch.channels_last))
        assert not same_bits(fused, maps)


@needs_triton
@pytest.mark.parametrize("shape", [(7, 16, 82, 82), (1, 8, 5, 3)])
def test_the_last_map_becomes_atens_float_planes(shape):
    """bias_to_planes gives (maps + bias).float().contiguous(): float32, plain NCHW, the same bits."""
    batch, channels, height, width = shape
    maps, bias = random_maps(batch, channels, max(height, width), seed=height)
    maps = maps[:, :, :height, :width].contiguous(memory_format=torch.channels_last)
    planes = bias_to_planes(maps, bias)
    assert planes.dtype == torch.float32 and planes.is_contiguous()
    assert same_bits(planes, (maps + bias.view(1, -1, 1, 1)).float().contiguous())


def camera_frames(num_envs: int) -> torch.Tensor:
    """Frames of a CUDA camera env a few steps in: people at several distances, the floor and the sky."""
    env = GroupJoinEnv(EnvConfig(num_envs=num_envs, obs_mode="camera", episode_steps=40), device="cuda")
    env.reset(seed=5)
    generator = torch.Generator(device="cpu").manual_seed(2)
    for _ in range(6):
        obs, *_ = env.step((torch.rand(num_envs, 2, generator=generator) * 2 - 1).cuda())
    frames = obs["image"].clone()
    env.close()
    return frames


@needs_triton
@pytest.mark.parametrize("layout", ["direct", "space_to_depth"])
def test_the_fused_encoder_gives_atens_features(layout):
    """The shipped saev-small (the camera presets' encoder) and a random ConvAE on camera frames, batches of 64 and 3:
    the fused FrozenEncoder's features equal those with ATen's epilogue, bit for bit."""
    frames = camera_frames(64)
    torch.manual_seed(0)
    for model in (load_pretrained("saev-small", "cuda"), ConvAE().cuda().eval()):
        if layout == "space_to_depth" and isinstance(model, ConvAE):
            continue
        fused = FrozenEncoder(model, "cuda", bf16=True, layout=layout, fused_epilogue=True)
        aten = FrozenEncoder(model, "cuda", bf16=True, layout=layout, fused_epilogue=False)
        assert fused.fused_epilogue and not aten.fused_epilogue
        for batch in (frames, frames[:3]):
            features = fused({"image": batch})
            assert features.dtype == torch.float32 and torch.isfinite(features).all()
            assert same_bits(features, aten({"image": batch}))


@needs_triton
def test_the_camera_preset_trains_the_same_with_the_fused_epilogue(tmp_path):
    """camera_speed-saev-ff (its eager bf16 encoder, the rollout as CUDA graphs), 16 envs of 80-step episodes for 3
    iterations, best.pt's greedy evaluation (16 envs) after each: with the fused epilogue it ends with ATen's weights
    and metrics, greedy scores included, bit for bit."""
    base = preset("camera_speed-saev-ff")
    assert base.net.encoder_bf16 and not base.net.encoder_compile and base.net.encoder_fused_epilogue
    runs = []
    for fused in (False, True):
        cfg = base.replace(env=base.env.replace(num_envs=16, episode_steps=80), device="cuda",
                           net=dataclasses.replace(base.net, encoder_fused_epilogue=fused),
                           total_steps=3 * 16 * base.ppo.num_steps, out=str(tmp_path / f"{fused}"), progress=False,
                           best_every=1, best_episodes=16)  # the greedy scorer's own encoder, eager, between replays
        result = train(cfg)
        runs.append((load_checkpoint(result.run_dir)["agent"], without_timing(read_metrics(result.run_dir)), None))
    assert sum(row["episodes"] for row in runs[0][1]) >= 16
    assert all("greedy_success_rate" in row for row in runs[0][1])
    assert_same_runs(*runs)


INTERPRETED = Path(__file__).with_name("data") / "epilogue_interpreted.py"


@pytest.mark.skipif(importlib.util.find_spec("triton") is None, reason="needs the triton package (the test extra)")
def test_the_kernels_under_tritons_interpreter_give_atens_cuda_bits():
    """The two Triton kernels run by Triton's interpreter on the CPU (its bf16 casts rounded to nearest, as the GPU's
    cvt.rn): the bias add, the planes and, with NumPy's expm1 flushing subnormals for libdevice's, the ELU give
    ATen's values bit for bit;
    and forward_fused gives the features of ATen's CUDA order (convolution without bias, bf16 add, ELU) for SAEV in
    both layouts and a ConvAE (tests/data/epilogue_interpreted.py prints one line per check)."""
    done = subprocess.run([sys.executable, str(INTERPRETED)], env={**os.environ, "TRITON_INTERPRET": "1"},
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.splitlines()
    assert lines == [f"{check} same" for check in (
        "bias_elu elu=True C=1 every bf16", "bias_elu elu=False C=16", "bias_elu elu=True C=16",
        "bias_elu elu=False C=3", "bias_elu elu=True C=3", "bias_elu elu=False C=64", "bias_elu elu=True C=64",
        "bias_to_planes (7, 16, 12, 10)", "bias_to_planes (1, 8, 5, 3)",
        "forward_fused SAEV direct", "forward_fused SAEV space_to_depth", "forward_fused ConvAE direct")]
