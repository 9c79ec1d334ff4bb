"""The folded inference encoder equals the unfolded eval model, runs channels-last, and needs no CUDA."""

import copy
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from gj_warp.errors import ConfigError
from gj_warp.sae import SAEV, ConvAE, Finn, InferenceEncoder
from gj_warp.sae.fold import batchnorm_affine, fold_affine_into_next_conv

REPO = Path(__file__).resolve().parent.parent


def randomise_batchnorms(model: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """Give every BatchNorm non-trivial statistics and affine parameters, so folding has work to do."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                n = module.num_features
                module.running_mean.copy_(torch.rand(n, generator=g) - 0.5)
                module.running_var.copy_(torch.rand(n, generator=g) * 1.5 + 0.5)
                module.weight.copy_(torch.rand(n, generator=g) + 0.5)
                module.bias.copy_(torch.rand(n, generator=g) - 0.5)
    return model.eval()


def test_forward_fold_of_an_affine_map_is_exact():
    """conv(a·x + b) == fold(a, b, conv)(x) for a valid-padding convolution."""
    torch.manual_seed(0)
    bn, conv = torch.nn.BatchNorm2d(4), torch.nn.Conv2d(4, 6, 3)
    randomise_batchnorms(bn)
    x = torch.randn(2, 4, 9, 9)
    with torch.no_grad():
        folded = fold_affine_into_next_conv(*batchnorm_affine(bn), conv)
        torch.testing.assert_close(folded(x), conv(bn(x)), rtol=1e-5, atol=1e-5)


def test_forward_fold_refuses_zero_padding():
    """With a zero border the shift b would be missing there, so folding is refused."""
    with pytest.raises(ValueError, match="valid padding"):
        fold_affine_into_next_conv(torch.ones(4), torch.zeros(4), torch.nn.Conv2d(4, 6, 3, padding=1))


@pytest.mark.parametrize("make", [SAEV, Finn, lambda: ConvAE(image_size=24)], ids=["saev", "finn", "convae"])
def test_folded_encoder_equals_the_eval_model(make):
    """InferenceEncoder(model)(x) == model.eval().encode(x), with random BN statistics and temperature."""
    torch.manual_seed(1)
    model = randomise_batchnorms(make())
    if hasattr(model, "temperature"):
        with torch.no_grad():
            model.temperature.fill_(0.6)
    images = torch.rand(3, 3, model.image_size, model.image_size)
    with torch.no_grad():
        expected = model.encode(images)
        got = InferenceEncoder(model)(images)
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=2e-5)


@pytest.mark.parametrize("make", [SAEV, Finn], ids=["saev", "finn"])
def test_a_temperature_scale_folds_as_the_model_with_that_temperature(make):
    """InferenceEncoder(model, temperature_scale=k) == the eval model whose temperature is k times its own."""
    torch.manual_seed(2)
    model = randomise_batchnorms(make())
    with torch.no_grad():
        model.temperature.fill_(0.2)
    images = torch.rand(3, 3, model.image_size, model.image_size)
    scaled = copy.deepcopy(model)
    with torch.no_grad():
        scaled.temperature.fill_(1.6)
        expected = scaled.encode(images)
        got = InferenceEncoder(model, temperature_scale=8.0)(images)
        plain = InferenceEncoder(model)(images)
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=2e-5)
    assert not torch.allclose(got, plain, atol=1e-3)  # the scale changed the points, and the model kept its own α
    assert model.temperature.item() == pytest.approx(0.2)


def test_a_temperature_scale_on_a_convae_is_refused():
    """ConvAE has no soft-argmax, so a temperature scale other than 1 is a clear error."""
    with pytest.raises(ConfigError) as err:
        InferenceEncoder(ConvAE(image_size=24), temperature_scale=4.0)
    assert str(err.value) == ("temperature_scale = 4.0 scales a soft-argmax, which SAEV and Finn have and ConvAE "
                              "does not; leave it at 1 for a ConvAE")


def test_folded_encoder_is_channels_last_and_frozen():
    """Its convolution weights are channels-last and need no gradient; it has no BatchNorm left."""
    encoder = InferenceEncoder(SAEV())
    assert all(c.weight.is_contiguous(memory_format=torch.channels_last) for c in encoder.convs)
    assert not any(p.requires_grad for p in encoder.parameters())
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in encoder.modules())


def test_folded_encoder_accepts_nchw_and_nhwc_memory():
    """Contiguous NCHW input and a channels-last view give the same features."""
    encoder = InferenceEncoder(randomise_batchnorms(SAEV()))
    images = torch.rand(2, 3, 96, 96)
    with torch.no_grad():
        torch.testing.assert_close(encoder(images), encoder(images.contiguous(memory_format=torch.channels_last)))


def test_encoder_runs_with_cuda_absent():
    """With no CUDA device visible the folded encoder runs on the CPU: float32 exact, bf16 close."""
    code = (
        "import torch; from gj_warp.sae import SAEV, InferenceEncoder\n"
        "assert not torch.cuda.is_available()\n"
        "m = SAEV().eval(); x = torch.rand(2, 3, 96, 96)\n"
        "f = InferenceEncoder(m)(x)\n"
        "assert f.dtype == torch.float32 and f.shape == (2, 48)\n"
        "torch.testing.assert_close(f, m.encode(x), rtol=1e-4, atol=2e-5)\n"
        "h = InferenceEncoder(m, bf16=True)(x)\n"
        "assert h.dtype == torch.float32\n"
        "torch.testing.assert_close(h, f, rtol=0.05, atol=2e-2)\n"
        "print('ok')\n"
    )
    env = {**os.environ, "CUDA_VISIBLE_DEVICES": "", "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, "-c", code], env=env, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr


@pytest.mark.parametrize("make", [SAEV, lambda: ConvAE(image_size=24)], ids=["saev", "convae"])
def test_bf16_on_the_cpu_stays_close_to_float32(make):
    """CPU bf16 autocast (oneDNN) changes features by at most ~1e-2: points, presence and codes."""
    torch.manual_seed(2)
    model = randomise_batchnorms(make())
    images = torch.rand(4, 3, model.image_size, model.image_size)
    with torch.no_grad():
        full = InferenceEncoder(model)(images)
        half = InferenceEncoder(model, bf16=True)(images)
    assert half.dtype == torch.float32
    torch.testing.assert_close(half, full, rtol=0.05, atol=2e-2)
    assert not torch.equal(half, full)  # bf16 really ran


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_bf16_encoder_on_cuda_is_close_to_float32():
    """On CUDA the bf16 path gives points within ~1e-2 of the float32 ones."""
    model = randomise_batchnorms(SAEV()).cuda()
    images = torch.rand(8, 3, 96, 96, device="cuda")
    with torch.no_grad():
        full = InferenceEncoder(model)(images)
        half = InferenceEncoder(model, bf16=True)(images)
    assert half.dtype == torch.float32
    torch.testing.assert_close(half, full, rtol=0.05, atol=2e-2)
