"""The inference encoder: an eval-mode encoder with every BatchNorm folded into a convolution.

In eval mode a BatchNorm is the per-channel affine map ``a·x + b`` (a = γ/√(var + ε), b = β − a·μ).
The encoder applies it *after* an ELU, so it cannot fold backwards into the convolution that precedes
it; it folds *forwards* into the next one instead: ``W ∗ (a·x + b) + c = (W·a) ∗ x + (c + Σ W·b)``.
That is exact only because the convolutions use valid padding (no zero border that would see ``b``
missing). The BatchNorm after SAEV's third convolution folds backwards, and so does the softmax
temperature (``softmax(h/α)``: divide the third convolution by α). What remains is three plain
convolutions, two ELUs and the soft-argmax.

The folded encoder runs channels-last (the memory order of the env's NHWC uint8 images, and the
faster layout for oneDNN on the CPU and for cuDNN on tensor cores), and optionally runs its
convolutions under bf16 autocast: on CUDA, and on the CPU through oneDNN where it has bf16 kernels for the CPU
(AVX512 or AMX: on the 2-core Xeon of the earlier sessions 2.5-4x the float32 rate). Elsewhere torch runs bf16
convolutions through its generic fallback: on an AVX2-only AMD EPYC (this project's 2 cores on 2026-12-18) the
saev-24 encoder did 255 images/s in bf16 against 1,800 in float32 (batch 64, one thread), so
``cpu_bf16_is_fast()`` says which a CPU is. The soft-argmax always runs in float32. Nothing in it needs CUDA.

``layout="space_to_depth"`` runs the same three convolutions in their 2×2 block form (gj_warp/sae/space_to_depth.py:
wider convolutions for tensor cores, 1.42x the multiply-adds); "direct" runs them as they are.
"""

from __future__ import annotations

import contextlib
import copy

import torch
import torch.nn.functional as F
from torch import nn

from gj_warp.errors import ConfigError
from gj_warp.sae.models import ConvAE, EncoderConvs, Finn, SAEV
from gj_warp.sae.space_to_depth import BLOCK, depth_to_space, space_to_depth, space_to_depth_conv
from gj_warp.sae.spatial import flatten_keypoints, spatial_keypoints

LAYOUTS = ("direct", "space_to_depth")
"""How InferenceEncoder runs its convolutions: as they are, or in 2×2 space-to-depth form (module docstring)."""


def cpu_bf16_is_fast() -> bool:
    """Whether oneDNN has bf16 convolutions for this CPU (torch's own test: AVX512 or AMX). Without them torch falls
    back to a generic convolution several times slower than float32 (module docstring)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a torch built without oneDNN, or one that renamed the op
        return False


def batchnorm_affine(bn: nn.BatchNorm2d) -> tuple[torch.Tensor, torch.Tensor]:
    """The eval-mode BatchNorm as (scale a, shift b) per channel."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return scale, bn.bias - scale * bn.running_mean


def fold_affine_into_next_conv(scale: torch.Tensor, shift: torch.Tensor, conv: nn.Conv2d) -> nn.Conv2d:
    """A copy of conv that computes conv(scale·x + shift) for per-input-channel scale and shift."""
    if conv.padding not in ((0, 0), "valid"):
        raise ValueError("folding an affine map forwards into a convolution is exact only with valid padding")
    folded = copy.deepcopy(conv)
    weight = conv.weight
    folded.weight.copy_(weight * scale.view(1, -1, 1, 1))
    folded.bias.copy_(conv.bias + (weight * shift.view(1, -1, 1, 1)).sum(dim=(1, 2, 3)))
    return folded


def fold_affine_into_conv_output(conv: nn.Conv2d, scale: torch.Tensor, shift: torch.Tensor) -> nn.Conv2d:
    """A copy of conv that computes scale·conv(x) + shift for per-output-channel scale and shift."""
    folded = copy.deepcopy(conv)
    folded.weight.copy_(conv.weight * scale.view(-1, 1, 1, 1))
    folded.bias.copy_(conv.bias * scale + shift)
    return folded


@torch.no_grad()
def fold_encoder_convs(encoder: EncoderConvs, temperature: torch.Tensor | None = None) -> nn.ModuleList:
    """The three convolutions of an encoder with its BatchNorms (and 1/temperature) folded in."""
    conv1 = copy.deepcopy(encoder.conv1)
    conv2 = fold_affine_into_next_conv(*batchnorm_affine(encoder.bn1), encoder.conv2)
    conv3 = fold_affine_into_next_conv(*batchnorm_affine(encoder.bn2), encoder.conv3)
    if encoder.bn3 is not None:
        conv3 = fold_affine_into_conv_output(conv3, *batchnorm_affine(encoder.bn3))
    if temperature is not None:
        inverse = (1.0 / temperature).expand(conv3.out_channels)
        conv3 = fold_affine_into_conv_output(conv3, inverse, torch.zeros_like(inverse))
    return nn.ModuleList([conv1, conv2, conv3])


class InferenceEncoder(nn.Module):
    """The eval-mode ``encode`` of a SAEV, ConvAE or Finn, folded, channels-last, frozen.

    ``InferenceEncoder(model)(images)`` equals ``model.eval().encode(images)`` up to float rounding.
    ``temperature_scale`` multiplies a spatial model's soft-argmax temperature α (softmax(h/α)), for a frozen
    encoder whose trained maps are too peaked (NetConfig.encoder_temperature_scale says why); 1 keeps it as trained.
    ``bf16=True`` runs the convolutions (and ConvAE's dense layer) under bf16 autocast on the input's
    device, CUDA or CPU; the soft-argmax and the returned features stay float32. ``layout`` is one of LAYOUTS;
    "space_to_depth" needs an even image size.
    """

    def __init__(self, model: SAEV | ConvAE | Finn, bf16: bool = False, temperature_scale: float = 1.0,
                 layout: str = "direct"):
        super().__init__()
        if not isinstance(model, (SAEV, ConvAE, Finn)):
            raise ConfigError(f"InferenceEncoder needs a SAEV, ConvAE or Finn model; got {type(model).__name__}")
        if layout not in LAYOUTS:
            raise ConfigError(f"InferenceEncoder layout = {layout!r} is not allowed; choose one of {', '.join(LAYOUTS)}")
        if layout == "space_to_depth" and model.image_size % BLOCK:
            raise ConfigError(f"InferenceEncoder layout = 'space_to_depth' needs an even image size; "
                              f"the model's is {model.image_size}")
        if isinstance(model, ConvAE) and temperature_scale != 1.0:
            raise ConfigError(f"temperature_scale = {temperature_scale!r} scales a soft-argmax, which SAEV and Finn "
                              "have and ConvAE does not; leave it at 1 for a ConvAE")
        self.model_name = model.name
        self.image_size = model.image_size
        self.feature_dim = model.feature_dim
        self.bf16 = bool(bf16)
        self.spatial = not isinstance(model, ConvAE)
        self.temperature_scale = float(temperature_scale)
        temperature = model.temperature.detach() * self.temperature_scale if self.spatial else None
        self.layout = layout
        self.convs = fold_encoder_convs(model.encoder, temperature)
        if layout == "space_to_depth":
            self.convs = nn.ModuleList(space_to_depth_conv(conv) for conv in self.convs)
        self.dense = None
        if not self.spatial:
            self.dense = self._dense_for_channels_last(model)
        self.to(next(model.parameters()).device)
        self.to(memory_format=torch.channels_last)
        self.requires_grad_(False)
        self.eval()

    @staticmethod
    @torch.no_grad()
    def _dense_for_channels_last(model: ConvAE) -> nn.Linear:
        """ConvAE's dense layer with its inputs reordered from (C, H, W) to (H, W, C).

        A channels-last map flattens in (H, W, C) order without a copy; permuting the weight's columns
        once saves a 430 kB transposition per image.
        """
        side = model.image_size - 14
        dense = copy.deepcopy(model.enc_dense)
        weight = model.enc_dense.weight.view(-1, 16, side, side).permute(0, 2, 3, 1)
        dense.weight.copy_(weight.reshape(dense.weight.shape))
        return dense

    @property
    def device(self) -> torch.device:
        return self.convs[0].weight.device

    def _precision(self, device: torch.device):
        """bf16 autocast on the input's device when asked for (CUDA or CPU), else nothing."""
        if not self.bf16 or device.type not in ("cuda", "cpu"):
            return contextlib.nullcontext()
        return torch.autocast(device.type, dtype=torch.bfloat16)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """[B, 3, H, W] float in [0, 1] -> [B, feature_dim] float32."""
        size = self.image_size
        if images.ndim != 4 or tuple(images.shape[1:]) != (3, size, size) or not images.is_floating_point():
            raise ConfigError(
                f"InferenceEncoder expects images of shape (B, 3, {size}, {size}), float in [0, 1]; "
                f"got {tuple(images.shape)} {images.dtype}"
            )
        blocked = self.layout == "space_to_depth"
        images = space_to_depth(images) if blocked else images.contiguous(memory_format=torch.channels_last)
        with self._precision(images.device):
            h = F.elu(self.convs[0](images))
            h = F.elu(self.convs[1](h))
            h = self.convs[2](h)
            if not self.spatial:
                h = F.elu(h)
        return self._head(h, images.device)

    def can_fuse(self, device: torch.device) -> bool:
        """Whether forward_fused can run here: a bf16 encoder whose convolutions have biases, on CUDA with Triton, whose
        kernels give ATen's bits there (gj_warp.sae.epilogue.check: once per device, and it synchronises, so ask before
        a CUDA graph's capture)."""
        from gj_warp.sae import epilogue

        return self.bf16 and all(conv.bias is not None for conv in self.convs) and epilogue.available(device) \
            and epilogue.check(device).usable

    def forward_fused(self, images: torch.Tensor) -> torch.Tensor:
        """forward() of bf16 images on CUDA, each convolution's bias and ELU in one Triton kernel: the same bits.

        ``images`` [B, 3, H, W] bf16 in [0, 1], as ``forward``'s float32 images become under its autocast (what
        gj_warp.sae.transform.images_to_bf16_network gives). For a bf16 encoder only: gj_warp/sae/epilogue.py says
        what is fused and why the features stay those of ``forward``, bit for bit.
        """
        size = self.image_size
        if not self.bf16 or images.dtype != torch.bfloat16 or images.device.type != "cuda" or images.ndim != 4 \
                or tuple(images.shape[1:]) != (3, size, size):
            raise ConfigError(f"InferenceEncoder.forward_fused needs a bf16 encoder and bf16 CUDA images of shape "
                              f"(B, 3, {size}, {size}); got a {'bf16' if self.bf16 else 'float32'} encoder and "
                              f"{tuple(images.shape)} {images.dtype} on {images.device}")
        return self._forward_fused(images)

    def _forward_fused(self, images: torch.Tensor) -> torch.Tensor:
        from gj_warp.sae.epilogue import bias_elu_, bias_to_planes, fits_planes

        blocked = self.layout == "space_to_depth"
        h = space_to_depth(images) if blocked else images.contiguous(memory_format=torch.channels_last)
        last = len(self.convs) - 1
        planes = None
        with self._precision(images.device):
            for i, conv in enumerate(self.convs):
                # the convolution as nn.Conv2d runs it under autocast, its bias left for the kernel to add
                h = F.conv2d(h, conv.weight, None, conv.stride, conv.padding, conv.dilation, conv.groups)
                bias = conv.bias.to(torch.bfloat16)
                if i == last and self.spatial and not blocked and fits_planes(conv.out_channels):
                    planes = bias_to_planes(h, bias)  # the soft-argmax's float32 planes, straight from the map
                else:
                    h = bias_elu_(h, bias, elu=i < last or not self.spatial)
        if planes is not None:  # outside the autocast, as in forward
            return flatten_keypoints(spatial_keypoints(planes, 1.0))
        return self._head(h, images.device)

    def _head(self, h: torch.Tensor, device: torch.device) -> torch.Tensor:
        """The last convolution's maps -> features: the soft-argmax, or ConvAE's dense layer."""
        if self.layout == "space_to_depth":  # back to pixels (contiguous NCHW: the soft-argmax reads each map whole)
            h = depth_to_space(h)
        if self.spatial:
            return flatten_keypoints(spatial_keypoints(h.float(), 1.0))
        # permute to NHWC: a view of the channels-last map, so the flatten below copies nothing (ConvAE's flatten copies
        # after depth_to_space).
        flat = h.permute(0, 2, 3, 1).reshape(h.shape[0], -1)
        with self._precision(device):
            code = F.elu(self.dense(flat))
        return code.float()
