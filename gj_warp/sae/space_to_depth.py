"""The folded encoder's convolutions in 2×2 space-to-depth form: the same function, wider convolutions.

The thesis' encoder convolutions are narrow for tensor cores: the first reads 3 channels, the last writes 16, and
the cuDNN kernels of those shapes run far below the card's rate (issue 16). Any stride-1 valid convolution with an
odd k×k kernel from C_in to C_out channels on an even-sized map is also a convolution on the map's 2×2
space-to-depth form (each 2×2 block of pixels one position of 4·C_in channels): output pixel (2i + a, 2j + b) of
the k×k convolution reads input pixels 2i + a + dy for dy < k, which lie in blocks i .. i + (k - 1) / 2 + a, so
the block form is a ((k + 1) / 2)² convolution from 4·C_in to 4·C_out channels whose output is the output's own
block form:

    W'[(a, b, o), (r, s, c), p, q] = W[o, c, 2p + r - a, 2q + s - b]   (0 where that tap lies outside the k×k kernel)

for an output phase (a, b), an input phase (r, s) and a block offset (p, q). On 96×96 frames the three convolutions
become 12 -> 256 channels 4×4 on 48×48 blocks, 256 -> 128 3×3 on 45×45 and 128 -> 64 3×3 on 43×43: 1.42x the
multiply-adds (the zero taps), every one of them in shapes that tensor cores fill. The ELUs and biases are per
pixel, so they act on the block form unchanged (the bias repeated per phase); only the last map goes back to
pixels, for the soft-argmax (or ConvAE's dense layer).

Channel order of a block: (r·2 + s)·C + c, which is what the NHWC memory of the frames gives when its rows and
columns are split in two (``space_to_depth``), so the frames reach the first convolution by one small copy.
"""

from __future__ import annotations

import torch
from torch import nn

BLOCK = 2
"""Side of the pixel blocks; 2 turns every convolution of the encoder into one with ≥ 12 input and ≥ 64 output channels."""


def space_to_depth_weight(weight: torch.Tensor) -> torch.Tensor:
    """A k×k kernel [C_out, C_in, k, k] (k odd) as its block form [4·C_out, 4·C_in, (k+1)/2, (k+1)/2] (module docstring)."""
    out_channels, in_channels, k, k_w = weight.shape
    if k != k_w or k % 2 == 0:
        raise ValueError(f"space_to_depth_weight needs a square kernel of odd size; got {k}×{k_w}")
    side = (k + 1) // 2
    blocked = weight.new_zeros(BLOCK, BLOCK, out_channels, BLOCK, BLOCK, in_channels, side, side)
    for a in range(BLOCK):
        for b in range(BLOCK):
            for dy in range(k):
                for dx in range(k):
                    # output phase (a, b) reads tap (dy, dx) from block offset p, input phase r (and q, s)
                    (p, r), (q, s) = divmod(a + dy, BLOCK), divmod(b + dx, BLOCK)
                    blocked[a, b, :, r, s, :, p, q] = weight[:, :, dy, dx]
    return blocked.reshape(BLOCK * BLOCK * out_channels, BLOCK * BLOCK * in_channels, side, side)


@torch.no_grad()
def space_to_depth_conv(conv: nn.Conv2d) -> nn.Conv2d:
    """The block form of a stride-1, valid-padding, odd-kernel convolution (module docstring)."""
    if conv.stride != (1, 1) or conv.padding not in ((0, 0), "valid") or conv.dilation != (1, 1) or conv.groups != 1:
        raise ValueError("space_to_depth_conv needs a stride-1, valid-padding, undilated, ungrouped convolution")
    weight = space_to_depth_weight(conv.weight)
    blocked = nn.Conv2d(weight.shape[1], weight.shape[0], weight.shape[2], bias=conv.bias is not None,
                        device=weight.device, dtype=weight.dtype)
    blocked.weight.copy_(weight)
    if conv.bias is not None:
        blocked.bias.copy_(conv.bias.repeat(BLOCK * BLOCK))
    return blocked


def space_to_depth(images: torch.Tensor) -> torch.Tensor:
    """[B, C, H, W] (H, W even) -> its block form [B, 4·C, H/2, W/2], channels-last in memory (one copy)."""
    batch, channels, height, width = images.shape
    nhwc = images.permute(0, 2, 3, 1)  # free for channels-last frames
    blocks = nhwc.reshape(batch, height // BLOCK, BLOCK, width // BLOCK, BLOCK, channels).permute(0, 1, 3, 2, 4, 5)
    return blocks.reshape(batch, height // BLOCK, width // BLOCK, BLOCK * BLOCK * channels).permute(0, 3, 1, 2)


def depth_to_space(blocks: torch.Tensor) -> torch.Tensor:
    """The inverse of space_to_depth: [B, 4·C, H, W] -> [B, C, 2H, 2W]."""
    batch, channels, height, width = blocks.shape
    channels //= BLOCK * BLOCK
    phases = blocks.reshape(batch, BLOCK, BLOCK, channels, height, width)  # [B, a, b, C, i, j]
    return phases.permute(0, 3, 4, 1, 5, 2).reshape(batch, channels, BLOCK * height, BLOCK * width)
