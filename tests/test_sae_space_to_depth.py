"""The space-to-depth layout: the block form of a convolution equals it, and the encoder's features do not change."""

import re

import pytest
import torch

from gj_warp.errors import ConfigError
from gj_warp.sae import SAEV, ConvAE, Finn, FrozenEncoder, InferenceEncoder, load_pretrained
from gj_warp.sae.space_to_depth import depth_to_space, space_to_depth, space_to_depth_conv, space_to_depth_weight

from test_sae_fold import randomise_batchnorms


def test_space_to_depth_puts_each_pixel_in_its_block_channel():
    """Block channel (r·2 + s)·C + c at block (i, j) holds pixel (2i + r, 2j + s) of channel c; depth_to_space undoes it."""
    images = torch.arange(2 * 3 * 6 * 8, dtype=torch.float32).reshape(2, 3, 6, 8)
    blocks = space_to_depth(images)
    assert blocks.shape == (2, 12, 3, 4) and blocks.is_contiguous(memory_format=torch.channels_last)
    for r, s, c, i, j in ((0, 0, 0, 0, 0), (1, 0, 2, 2, 1), (0, 1, 1, 1, 3), (1, 1, 2, 2, 3)):
        assert blocks[1, (r * 2 + s) * 3 + c, i, j] == images[1, c, 2 * i + r, 2 * j + s]
    assert torch.equal(depth_to_space(blocks), images)


def test_block_weight_places_each_tap_by_hand():
    """For a 3×3 kernel the block kernel is 2×2: tap (dy, dx) = (2p + r − a, 2q + s − b), zero outside the kernel."""
    weight = torch.arange(9, dtype=torch.float32).reshape(1, 1, 3, 3) + 1.0  # W[0, 0, dy, dx] = 3·dy + dx + 1
    blocked = space_to_depth_weight(weight)
    assert blocked.shape == (4, 4, 2, 2)
    # output phase (a, b) = (1, 0) is channel 2; input phase (r, s) = (0, 1) is channel 1
    assert blocked[2, 1, 1, 0] == weight[0, 0, 1, 1] == 5.0  # p = 1, q = 0: dy = 2 + 0 − 1 = 1, dx = 0 + 1 − 0 = 1
    assert blocked[2, 1, 0, 0] == 0.0  # dy = 0 + 0 − 1 = −1: outside the kernel
    assert blocked[0, 3, 1, 1] == 0.0  # (a, b) = (0, 0), (r, s) = (1, 1), p = q = 1: dy = dx = 3, outside
    assert blocked[0, 0, 1, 1] == weight[0, 0, 2, 2] == 9.0
    assert int((blocked != 0).sum()) == 4 * 9  # each output phase uses every tap once
    with pytest.raises(ValueError, match=re.escape("space_to_depth_weight needs a square kernel of odd size; got 4×4")):
        space_to_depth_weight(torch.ones(1, 1, 4, 4))


@pytest.mark.parametrize("kernel", [3, 5, 7])
def test_the_block_form_of_a_convolution_equals_it(kernel):
    """depth_to_space(blocked(space_to_depth(x))) == conv(x) in float64, for the encoder's kernel sizes and a 3×3."""
    torch.manual_seed(kernel)
    conv = torch.nn.Conv2d(5, 6, kernel).double()
    images = torch.randn(2, 5, 20, 18, dtype=torch.float64)
    blocked = space_to_depth_conv(conv)
    assert blocked.in_channels == 20 and blocked.out_channels == 24 and blocked.kernel_size == ((kernel + 1) // 2,) * 2
    with torch.no_grad():
        torch.testing.assert_close(depth_to_space(blocked(space_to_depth(images))), conv(images), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="stride-1, valid-padding"):
        space_to_depth_conv(torch.nn.Conv2d(2, 2, 3, padding=1))


@pytest.mark.parametrize("make", [SAEV, Finn, lambda: ConvAE(image_size=24)], ids=["saev", "finn", "convae"])
def test_the_space_to_depth_encoder_gives_the_direct_features(make):
    """InferenceEncoder(layout='space_to_depth') == the direct layout in float32, BatchNorms and temperature folded."""
    torch.manual_seed(1)
    model = randomise_batchnorms(make())
    if hasattr(model, "temperature"):
        with torch.no_grad():
            model.temperature.fill_(0.002)  # peaked maps: points far from the centre, so a misplaced pixel would show
    images = torch.rand(3, 3, model.image_size, model.image_size)
    with torch.no_grad():
        direct = InferenceEncoder(model)(images)
        blocked = InferenceEncoder(model, layout="space_to_depth")(images)
    assert blocked.shape == direct.shape and direct.abs().max() > 0.1
    # float32 rounding amplified by the 1/α of a peaked softmax; a pixel out of place moves a point by ~2/82
    torch.testing.assert_close(blocked, direct, rtol=0.0, atol=1e-4)


def test_the_space_to_depth_encoder_gives_the_shipped_encoders_features():
    """saev-24, as quick-camera uses it (temperature ×8), encodes frames alike in both layouts, float32 and bf16."""
    model = load_pretrained("saev-24")
    torch.manual_seed(3)
    images = torch.rand(4, 3, 24, 24)
    for bf16, atol in ((False, 1e-5), (True, 2e-2)):
        with torch.no_grad():
            direct = InferenceEncoder(model, bf16=bf16, temperature_scale=8.0)(images)
            blocked = InferenceEncoder(model, bf16=bf16, temperature_scale=8.0, layout="space_to_depth")(images)
        torch.testing.assert_close(blocked, direct, rtol=0.0, atol=atol)


def test_bad_layouts_are_clear_errors():
    """An unknown layout, space-to-depth on an odd image size and a FrozenEncoder changing a built layout are refused."""
    from gj_warp.ppo.config import NetConfig

    with pytest.raises(ConfigError, match=re.escape(
            "InferenceEncoder layout = 'nchw' is not allowed; choose one of direct, space_to_depth")):
        InferenceEncoder(SAEV(image_size=24), layout="nchw")
    with pytest.raises(ConfigError, match=re.escape(
            "InferenceEncoder layout = 'space_to_depth' needs an even image size; the model's is 25")):
        InferenceEncoder(SAEV(image_size=25), layout="space_to_depth")
    with pytest.raises(ConfigError, match=re.escape(
            "FrozenEncoder layout = 'space_to_depth' cannot change an InferenceEncoder built with 'direct'")):
        FrozenEncoder(InferenceEncoder(SAEV(image_size=24)), layout="space_to_depth")
    with pytest.raises(ConfigError, match=re.escape("NetConfig.encoder_layout")):
        NetConfig(encoder_layout="blocks")


def test_conv_of_the_block_form_has_the_expected_multiply_adds():
    """On 96×96 frames the block form does 1.42x the direct multiply-adds (module docstring)."""
    def macs(conv, side):
        out = side - conv.kernel_size[0] + 1
        return out * out * conv.out_channels * conv.in_channels * conv.kernel_size[0] ** 2

    folded = InferenceEncoder(SAEV())
    blocked = InferenceEncoder(SAEV(), layout="space_to_depth")
    direct = sum(macs(c, s) for c, s in zip(folded.convs, (96, 90, 86)))
    block = sum(macs(c, s) for c, s in zip(blocked.convs, (48, 45, 43)))
    assert block / direct == pytest.approx(1.421, abs=0.001)
