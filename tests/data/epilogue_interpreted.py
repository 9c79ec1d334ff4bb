"""gj_warp/sae/epilogue_kernels.py under Triton's interpreter on the CPU, against ATen's CUDA order of operations.

Run with TRITON_INTERPRET=1 by tests/test_encoder_epilogue.py; prints "<check> same" or "<check> DIFFERENT" per check.
Two stand-ins make the interpreter compute what the GPU does: its float32 -> bf16 casts truncate, where the GPU's
cvt.rn rounds to nearest even as torch does, and its bf16 -> float32 casts lose subnormals, so torch casts both here;
and it has no libdevice, so the kernel's expm1 is NumPy's flushing subnormals as Triton's libdevice does, the reference's
NumPy's as ATen's (on a GPU, epilogue.check compares libdevice's with ATen's over every bf16 value).
"""

import types

import numpy as np
import torch
import torch.nn.functional as F
import triton.language as tl
from triton.runtime import interpreter

from gj_warp.sae import ConvAE, SAEV, InferenceEncoder, epilogue, epilogue_kernels
from gj_warp.sae.epilogue import BLOCK, PIXELS, Check, every_bf16, same_bits, triton_cdiv
from gj_warp.sae.transform import images_to_bf16_network, images_to_network

builder = interpreter.InterpreterBuilder
truncating_cast = builder.cast_impl


def cast_to_nearest(self, src, dst_type):
    if src.dtype.scalar == tl.float32 and dst_type.scalar == tl.bfloat16:
        rounded = torch.from_numpy(np.ascontiguousarray(src.data)).to(torch.bfloat16).view(torch.int16).numpy()
        return interpreter.TensorHandle(rounded.view(np.uint16), dst_type.scalar)
    if src.dtype.scalar == tl.bfloat16 and dst_type.scalar == tl.float32:  # exact, subnormals too
        bits = torch.from_numpy(np.ascontiguousarray(src.data).view(np.int16))
        return interpreter.TensorHandle(bits.view(torch.bfloat16).float().numpy(), dst_type.scalar)
    return truncating_cast(self, src, dst_type)


builder.cast_impl = cast_to_nearest
builder.create_fp_trunc = lambda self, src, dst_type: self.cast_impl(src, dst_type)


def flushing_expm1(z):
    """libdevice's expm1 as Triton links it, flushing subnormals (measured on an H200, triton 3.6: +0 for -0 and for
    every negative subnormal, where ATen's expm1 gives z), NumPy's expm1 elsewhere."""
    data = z.handle.data
    flushed = np.where(np.abs(data) < np.float32(2.0**-126), np.float32(0.0), np.expm1(data)).astype(np.float32)
    return tl.tensor(interpreter.TensorHandle(flushed, tl.float32), z.type)


epilogue_kernels.libdevice = types.SimpleNamespace(expm1=flushing_expm1)
# the CPU stands in for the CUDA device the host functions insist on
epilogue._check_map = lambda maps, bias: None
epilogue.check = lambda device: Check(True, True)


def elu(values: torch.Tensor) -> torch.Tensor:
    """ATen's CUDA bf16 ELU (x if x > 0 else expm1(x) in float32, rounded to bf16), NumPy's expm1 for CUDA's."""
    x = values.float()
    return torch.where(x > 0, x, torch.from_numpy(np.expm1(x.numpy()))).to(torch.bfloat16)


def report(name: str, same: bool) -> None:
    print(f"{name} {'same' if same else 'DIFFERENT'}")


def launch_bias_elu(maps, bias, do_elu):
    epilogue_kernels.bias_elu[(triton_cdiv(maps.numel(), BLOCK),)](maps, bias, maps.numel(), CHANNELS=maps.shape[1],
                                                                    ELU=do_elu, BLOCK=BLOCK)


def channels_last(shape, generator) -> torch.Tensor:
    return (torch.randn(shape, generator=generator) * 3).to(torch.bfloat16).contiguous(memory_format=torch.channels_last)


def aten_cuda_forward(encoder: InferenceEncoder, images: torch.Tensor) -> torch.Tensor:
    """InferenceEncoder.forward as ATen runs it on CUDA: each convolution without its bias, then a bf16 add, then ELU."""
    from gj_warp.sae.space_to_depth import space_to_depth

    blocked = encoder.layout == "space_to_depth"
    h = space_to_depth(images) if blocked else images.contiguous(memory_format=torch.channels_last)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        for i, conv in enumerate(encoder.convs):
            h = F.conv2d(h, conv.weight, None, conv.stride, conv.padding, conv.dilation, conv.groups)
            h = h + conv.bias.to(torch.bfloat16).view(1, -1, 1, 1)
            if i < len(encoder.convs) - 1 or not encoder.spatial:
                h = elu(h)
    return encoder._head(h, images.device)


def main() -> None:
    generator = torch.Generator().manual_seed(0)
    values = every_bf16(torch.device("cpu"))
    fused = values.clone()
    launch_bias_elu(fused, torch.full((1,), -0.0, dtype=torch.bfloat16), True)
    report("bias_elu elu=True C=1 every bf16", same_bits(fused, elu(values)))
    for channels in (16, 3, 64):
        maps = channels_last((3, channels, 11, 13), generator)
        bias = torch.randn(channels, generator=generator).to(torch.bfloat16)
        added = maps + bias.view(1, -1, 1, 1)
        for do_elu in (False, True):
            fused = maps.clone()
            launch_bias_elu(fused, bias, do_elu)
            want = elu(added) if do_elu else added
            report(f"bias_elu elu={do_elu} C={channels}", same_bits(fused, want.contiguous(memory_format=torch.channels_last)))
    for shape in ((7, 16, 12, 10), (1, 8, 5, 3)):
        maps = channels_last(shape, generator)
        bias = torch.randn(shape[1], generator=generator).to(torch.bfloat16)
        planes = torch.empty(shape, dtype=torch.float32)
        epilogue_kernels.bias_to_planes[(shape[0], triton_cdiv(shape[2] * shape[3], PIXELS))](
            maps, bias, planes, shape[2] * shape[3], CHANNELS=shape[1], PIXELS=PIXELS)
        report(f"bias_to_planes {shape}", same_bits(planes, (maps + bias.view(1, -1, 1, 1)).float().contiguous()))
    torch.manual_seed(0)
    frames = torch.randint(0, 256, (2, 96, 96, 3), dtype=torch.uint8, generator=generator)
    for model, layout in ((SAEV().eval(), "direct"), (SAEV().eval(), "space_to_depth"), (ConvAE().eval(), "direct")):
        encoder = InferenceEncoder(model, bf16=True, layout=layout)
        features = encoder._forward_fused(images_to_bf16_network(frames))
        report(f"forward_fused {type(model).__name__} {layout}",
               same_bits(features, aten_cuda_forward(encoder, images_to_network(frames))))


if __name__ == "__main__":
    main()
