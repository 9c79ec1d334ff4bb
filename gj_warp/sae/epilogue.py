"""The eager bf16 encoder's pointwise work after each convolution, one Triton kernel a convolution, bit for bit.

After cuDNN's bf16 convolution ATen adds the bias in a pass of its own: a broadcast over a channels-last map,
which its vectorised kernels do not take. The ELU then reads the map again, and for the soft-argmax the last map
is converted to float32, divided by a temperature of 1 and copied into planes. At the preset's 256 envs on an
H100 the bias adds took 0.31 s and the ELUs 0.14 s of the 2.35 s of GPU time of a training run, against the
convolutions' 1.11 s, and the copies and divisions, some of them these, 0.19 s more
(docs/profiles/2026-12-21-h100/camera_speed-saev-ff-preset.txt).

The kernels here do that work in one pass over each map, in the same order and precision: the float32 sum of the
bf16 map and the bf16 bias rounded to bf16 (ATen's add), then the ELU in float32, x if x > 0 else expm1(x),
rounded to bf16 (ATen's elu_kernel with alpha = scale = 1). So the features are the same bits, and a preset's
training does not change. Triton's expm1 is libdevice's, linked flushing subnormals: on [-2**-126, 0], where
ATen's expm1(x) is x and Triton's +0, the kernel takes x (found on an H200, 2026-12-24). That it gives ATen's bf16
ELU is checked once per device over every bf16 value (`check`, which also compares the bias add and the planes with
ATen's on random maps), and where it does not, the ELU stays ATen's (in place, after the fused add); where the
kernels fail to build or differ, the encoder keeps ATen's ops. So a device where they differ is slower, never different.

CUDA only, and Triton is imported on first use: the CPU path does not need it.
"""

from __future__ import annotations

import functools
import importlib.util
import warnings
from typing import NamedTuple

import torch
import torch.nn.functional as F

from gj_warp.errors import StateError

BLOCK = 2048
"""Elements of a map per program of the bias-and-ELU kernel."""
PIXELS = 64
"""Pixels per program of the planes kernel (by all the map's channels)."""


@functools.cache
def _kernels():
    """The two Triton kernels, imported on first use (importing Triton takes a second and is not needed on the CPU)."""
    from gj_warp.sae.epilogue_kernels import bias_elu, bias_to_planes

    return bias_elu, bias_to_planes


def available(device: torch.device) -> bool:
    """Whether the kernels can run on ``device``: CUDA with Triton installed."""
    return torch.device(device).type == "cuda" and has_triton()


# torch answers with a private helper, the one its compiler asks. pyproject lets users keep their own torch, so where
# a release has moved it the public approximation answers instead of an ImportError.
def has_triton() -> bool:
    """Whether Triton can build kernels here (torch.compile's CUDA backend, and this module's)."""
    try:
        from torch.utils._triton import has_triton as torch_has_triton
    except ImportError:
        return importlib.util.find_spec("triton") is not None
    return bool(torch_has_triton())


def _check_map(maps: torch.Tensor, bias: torch.Tensor) -> None:
    if (maps.dtype != torch.bfloat16 or maps.ndim != 4 or maps.device.type != "cuda"
            or not maps.is_contiguous(memory_format=torch.channels_last)):
        raise StateError(f"the fused epilogue needs a channels-last bf16 CUDA map (B, C, H, W); got "
                         f"{tuple(maps.shape)} {maps.dtype} on {maps.device}")
    if bias.dtype != torch.bfloat16 or tuple(bias.shape) != (maps.shape[1],) or bias.device != maps.device:
        raise StateError(f"the fused epilogue needs a bf16 bias of shape ({maps.shape[1]},) on {maps.device}; got "
                         f"{tuple(bias.shape)} {bias.dtype} on {bias.device}")


def _launch_bias_elu(maps: torch.Tensor, bias: torch.Tensor, elu: bool) -> None:
    n = maps.numel()
    if n:
        _kernels()[0][(triton_cdiv(n, BLOCK),)](maps, bias.contiguous(), n, CHANNELS=maps.shape[1], ELU=elu,
                                                  BLOCK=BLOCK)


def bias_elu_(maps: torch.Tensor, bias: torch.Tensor, elu: bool = True) -> torch.Tensor:
    """In place: ``maps = F.elu(maps + bias)`` (or ``maps + bias``) as ATen computes it in bf16, in one pass.

    ``maps`` a channels-last bf16 CUDA convolution output (B, C, H, W), ``bias`` its (C,) bf16 bias. Returns ``maps``.
    """
    _check_map(maps, bias)
    fuse_elu = elu and check(maps.device).fuses_elu
    _launch_bias_elu(maps, bias, fuse_elu)
    if elu and not fuse_elu:
        F.elu(maps, inplace=True)
    return maps


def bias_to_planes(maps: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``(maps + bias).float().contiguous()`` as ATen computes it, in one pass: float32 (B, C, H, W) in plain NCHW.

    The soft-argmax's input: the last convolution's channels-last bf16 map plus its bias, rounded to bf16 as ATen's
    add rounds it, then widened exactly. The channel count must be a power of two (Triton's block shapes).
    """
    _check_map(maps, bias)
    batch, channels, height, width = maps.shape
    if not fits_planes(channels):
        raise StateError(f"bias_to_planes needs a power-of-two channel count; got {channels}")
    planes = torch.empty((batch, channels, height, width), dtype=torch.float32, device=maps.device)
    pixels = height * width
    if maps.numel():
        _kernels()[1][(batch, triton_cdiv(pixels, PIXELS))](maps, bias.contiguous(), planes, pixels, CHANNELS=channels,
                                                              PIXELS=PIXELS)
    return planes


def fits_planes(channels: int) -> bool:
    """Whether bias_to_planes takes a map of this many channels: a power of two (Triton's block shapes)."""
    return channels > 0 and not channels & (channels - 1)


def triton_cdiv(a: int, b: int) -> int:
    """⌈a / b⌉, the number of programs a grid needs."""
    return -(-a // b)


def every_bf16(device: torch.device) -> torch.Tensor:
    """All 65,536 bf16 bit patterns (NaNs and infinities included), as a (1, 1, 256, 256) channels-last map."""
    bits = torch.arange(-(1 << 15), 1 << 15, dtype=torch.int32, device=device).to(torch.int16)
    return bits.view(torch.bfloat16).reshape(1, 1, 256, 256).contiguous(memory_format=torch.channels_last)


def same_bits(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Whether two bf16 or float32 tensors hold the same values bit for bit, any NaN matching any NaN."""
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    as_int = {torch.bfloat16: torch.int16, torch.float32: torch.int32}[a.dtype]
    nan = torch.isnan(a)
    return bool(torch.equal(nan, torch.isnan(b))
                and torch.equal(a.view(as_int)[~nan], b.view(as_int)[~nan]))


class Check(NamedTuple):
    """What the once-per-device check found."""

    usable: bool
    """The kernels built, ran and gave ATen's bias add and float planes bit for bit."""
    fuses_elu: bool
    """The fused ELU is ATen's for every bf16 value too."""


@functools.cache
def _check(device: str) -> Check:
    device = torch.device(device)
    generator = torch.Generator(device="cpu").manual_seed(0)
    maps = (torch.randn(3, 16, 7, 9, generator=generator) * 3).to(torch.bfloat16).to(device)
    maps = maps.contiguous(memory_format=torch.channels_last)
    bias = torch.randn(16, generator=generator).to(torch.bfloat16).to(device)
    values = every_bf16(device)
    try:
        added = maps.clone()
        _launch_bias_elu(added, bias, False)
        planes = bias_to_planes(maps, bias)
        elu = values.clone()
        # a bias of -0.0 leaves every value as it is (x + -0 = x, the sign of a zero included): the ELU alone
        _launch_bias_elu(elu, torch.full((1,), -0.0, dtype=torch.bfloat16, device=device), True)
    except Exception as err:  # Triton's compile and launch errors have no common base class
        warnings.warn(f"gj_warp's fused encoder epilogue failed on {device} ({type(err).__name__}: {err}); the frozen "
                      "encoder runs ATen's ops instead, with the same features", RuntimeWarning, stacklevel=3)
        return Check(False, False)
    want = maps + bias.view(1, -1, 1, 1)
    usable = same_bits(added, want.contiguous(memory_format=torch.channels_last)) \
        and same_bits(planes, want.float().contiguous())
    if not usable:
        warnings.warn(f"gj_warp's fused encoder epilogue does not add the bias as ATen does on {device}; the frozen "
                      "encoder runs ATen's ops instead", RuntimeWarning, stacklevel=3)
    return Check(usable, usable and same_bits(elu, F.elu(values)))


def check(device: torch.device) -> Check:
    """Whether the kernels give ATen's bits on ``device`` (a CUDA device), and the ELU too: run once per device, on
    random maps for the bias add and the planes, on every bf16 value for the ELU. Call it before a CUDA graph captures
    the encoder: it synchronises."""
    device = torch.device(device)
    index = device.index if device.index is not None else torch.cuda.current_device()
    return _check(f"cuda:{index}")

