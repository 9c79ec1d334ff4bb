"""Triton device code of gj_warp/sae/epilogue.py, which says what each kernel replaces and why it gives ATen's bits.

At module scope, so that Triton finds tl and libdevice among the kernels' globals; imported only where they run.
"""

import triton
import triton.language as tl
from triton.language.extra import libdevice


@triton.jit
def bias_elu(maps, bias, n, CHANNELS: tl.constexpr, ELU: tl.constexpr, BLOCK: tl.constexpr):
    """In place over a channels-last bf16 map of n values: bf16(x + bias), then bf16(ELU) of that if ELU."""
    # a channels-last map is its values in (N, H, W, C) order, so a value's channel is its index mod C
    offsets = tl.program_id(0).to(tl.int64) * BLOCK + tl.arange(0, BLOCK)
    inside = offsets < n
    x = tl.load(maps + offsets, mask=inside).to(tl.float32)
    b = tl.load(bias + offsets % CHANNELS, mask=inside).to(tl.float32)
    y = (x + b).to(tl.bfloat16)
    if ELU:
        z = y.to(tl.float32)
        # Triton links libdevice flushing subnormals (its expm1 gives +0 for -0 and every negative subnormal), while
        # ATen's expm1 gives z itself there: on [-2**-126, 0] the correctly rounded expm1(z) is z, so take z there as
        # for z > 0 (a NaN fails the comparison and stays NaN through expm1, as in ATen)
        y = tl.where(z >= -1.1754943508222875e-38, z, libdevice.expm1(z)).to(tl.bfloat16)
    tl.store(maps + offsets, y, mask=inside)


@triton.jit
def bias_to_planes(maps, bias, planes, pixels, CHANNELS: tl.constexpr, PIXELS: tl.constexpr):
    """float32 NCHW planes of bf16(x + bias) for a channels-last bf16 map: one image's PIXELS pixels a program."""
    # read along the channels (NHWC), written along the pixels (NCHW)
    image = tl.program_id(0).to(tl.int64)
    pixel = tl.program_id(1) * PIXELS + tl.arange(0, PIXELS)
    channel = tl.arange(0, CHANNELS)
    inside = (pixel < pixels)[:, None]
    x = tl.load(maps + image * pixels * CHANNELS + pixel[:, None] * CHANNELS + channel[None, :], mask=inside)
    b = tl.load(bias + channel).to(tl.float32)
    y = (x.to(tl.float32) + b[None, :]).to(tl.bfloat16).to(tl.float32)
    tl.store(planes + image * pixels * CHANNELS + channel[None, :] * pixels + pixel[:, None], y, mask=inside)
