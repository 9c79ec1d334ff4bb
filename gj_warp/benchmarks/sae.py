"""State representation: encoder images/s at 96×96 and training throughput (issue 4).

Encoder rows compare the plain eval-mode torch model (``model.eval().encode`` on contiguous NCHW input,
the baseline) with the folded inference encoder (BatchNorm folded into the convolutions, channels-last),
in float32 and under bf16 autocast (cuDNN on CUDA; oneDNN on the CPU, fast with AMX/AVX512-BF16);
the ``transform`` row is the whole observation transform
(uint8 NHWC frames -> features, the conversion included). On CUDA float32 convolutions run as TF32 where
cuDNN allows it (torch's default). The training row times Adam steps on the SPEC §7 loss over random
triplets, so it measures the model alone (rendering the frames is the camera benchmark's business);
images/s there counts the 3 frames of each triplet that go through the encoder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch
import torch.nn.functional as F

from gj_warp.benchmarks import synchronize, timed
from gj_warp.results import device_name

SECTION = "sae"
TITLE = "State representation: encoder images/s at 96×96 and training throughput"


@dataclass(frozen=True)
class Config:
    device: str = "cpu"
    """'cpu' or 'cuda[:N]'."""
    models: tuple[str, ...] = ("saev",)
    """Autoencoders to measure: 'saev', 'convae', 'finn'."""
    batch_sizes: Optional[list[int]] = None
    """Encoder batch sizes (default: 256 and 4096 on CUDA, 256 on the CPU)."""
    train_batch: Optional[int] = None
    """Triplets per training step (default: 128 on CUDA, 16 on the CPU; 0 skips the training row)."""
    image_size: int = 96
    """Square image side in pixels (SPEC §6: 96)."""
    num_threads: int = 0
    """CPU torch threads (0: torch's default)."""
    min_seconds: float = 2.0
    """Time each row for at least this long."""
    seed: int = 0
    """Seed of the random weights and images."""
    explore: bool = False
    """Also time the encoder variants tried for issue 16 (the folded convolutions called directly on uint8
    NHWC frames: bf16 or fp16 weights, the input padded to 4 or 8 channels, a CUDA graph of the call, and
    with --compile torch.compile, also of the folded encoder in both layouts; on CUDA each convolution of both
    layouts alone); each row says how far its features are from the folded bf16 encoder's."""
    cudnn_benchmark: bool = False
    """CUDA: let cuDNN time its algorithms for each convolution shape (torch.backends.cudnn.benchmark)."""
    compile: bool = False
    """With --explore on CUDA: also torch.compile the direct bf16 encoder (minutes of compiling)."""


class DirectEncoder(torch.nn.Module):
    """The folded convolutions of an InferenceEncoder called on uint8 NHWC frames, with their weights cast to
    ``dtype`` once (no autocast) and the frames zero-padded to ``channels`` (cuDNN's tensor-core kernels want
    channel counts in multiples of 8); the soft-argmax runs in float32, as in the InferenceEncoder."""

    def __init__(self, folded, dtype: torch.dtype, channels: int = 3):
        super().__init__()
        weights = [conv.weight.detach() for conv in folded.convs]
        if channels > 3:
            pad = torch.zeros(weights[0].shape[0], channels - 3, *weights[0].shape[2:], device=weights[0].device)
            weights[0] = torch.cat([weights[0], pad], dim=1)
        self.weights = [w.to(dtype).contiguous(memory_format=torch.channels_last) for w in weights]
        self.biases = [conv.bias.detach().to(dtype) for conv in folded.convs]
        self.dtype, self.channels = dtype, channels

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        from gj_warp.sae.spatial import flatten_keypoints, spatial_keypoints

        x = frames.to(self.dtype) * (1.0 / 255.0)
        if self.channels > 3:
            x = F.pad(x, (0, self.channels - 3))
        h = x.permute(0, 3, 1, 2)  # NCHW view of NHWC memory: channels-last
        h = F.elu(F.conv2d(h, self.weights[0], self.biases[0]))
        h = F.elu(F.conv2d(h, self.weights[1], self.biases[1]))
        h = F.conv2d(h, self.weights[2], self.biases[2])
        return flatten_keypoints(spatial_keypoints(h.float(), 1.0))


def _graphed(fn, device: torch.device):
    """A CUDA graph of ``fn()`` (its output tensor is overwritten by every replay)."""
    stream = torch.cuda.Stream(device)
    stream.wait_stream(torch.cuda.current_stream(device))
    with torch.cuda.stream(stream):
        for _ in range(3):
            fn()
    torch.cuda.current_stream(device).wait_stream(stream)
    graph = torch.cuda.CUDAGraph()
    with torch.cuda.graph(graph):
        fn()
    return graph.replay


def _conv_variants(encoder, images: torch.Tensor, layout: str) -> list[tuple]:
    """(variant, precision, fn, None): each bf16 convolution of a folded encoder alone, on its own input."""
    from gj_warp.sae.space_to_depth import space_to_depth

    variants = []
    with torch.no_grad(), torch.autocast(images.device.type, dtype=torch.bfloat16):
        h = space_to_depth(images) if layout == "space_to_depth" else images.contiguous(memory_format=torch.channels_last)
        for number, conv in enumerate(encoder.convs, start=1):
            shape = f"{conv.in_channels}->{conv.out_channels} {conv.kernel_size[0]}x{conv.kernel_size[1]} on {h.shape[-1]}²"
            def call(conv=conv, h=h):
                with torch.autocast(h.device.type, dtype=torch.bfloat16):
                    return conv(h)

            variants.append((f"{layout} conv{number} alone ({shape})", "bf16", call, None))
            h = conv(h)
    return variants


def _explore_variants(folded_bf16, blocked_bf16, frames: torch.Tensor, images: torch.Tensor, device: torch.device,
                      cfg: Config) -> list[tuple]:
    """(variant, precision, fn, features fn) of the issue-16 encoder variants; ``blocked_bf16`` is the folded bf16
    encoder in space-to-depth layout, or None where the image size is odd."""
    cuda = device.type == "cuda"
    layouts = [("folded channels-last", "direct", folded_bf16)]
    if blocked_bf16 is not None:
        layouts.append(("folded space-to-depth", "space_to_depth", blocked_bf16))
    variants = []
    if cuda and cfg.compile:
        for name, _, encoder in layouts:
            compiled = torch.compile(encoder, dynamic=False)
            call = lambda compiled=compiled: compiled(images)  # noqa: E731
            variants.append((f"{name}, torch.compile", "bf16", call, call))
    if cuda:
        for _, layout, encoder in layouts:
            variants += _conv_variants(encoder, images, layout)
    precisions = ((torch.bfloat16, "bf16"), (torch.float16, "fp16")) if cuda else ((torch.bfloat16, "bf16"),)
    for dtype, precision in precisions:
        for channels in (3, 4, 8):
            direct = DirectEncoder(folded_bf16, dtype, channels)
            call = lambda direct=direct: direct(frames)  # noqa: E731
            variants.append((f"direct on uint8 NHWC, {channels} input channels", precision, call, call))
    if cuda:
        direct = DirectEncoder(folded_bf16, torch.bfloat16)
        with torch.no_grad():
            replay = _graphed(lambda: direct(frames), device)
        variants.append(("direct, CUDA graph", "bf16", replay, lambda: direct(frames)))
        if cfg.compile:
            compiled = torch.compile(DirectEncoder(folded_bf16, torch.bfloat16), dynamic=False)
            call = lambda: compiled(frames)  # noqa: E731
            variants.append(("direct, torch.compile", "bf16", call, call))
    return variants


def _encoder_rows(model, name: str, batch: int, device: torch.device, cfg: Config) -> list[dict]:
    from gj_warp.sae import FrozenEncoder, InferenceEncoder

    size = cfg.image_size
    generator = torch.Generator(device="cpu").manual_seed(cfg.seed)
    frames = torch.randint(0, 256, (batch, size, size, 3), dtype=torch.uint8, generator=generator).to(device)
    nchw = (frames.permute(0, 3, 1, 2).float() / 255.0).contiguous()
    channels_last = nchw.contiguous(memory_format=torch.channels_last)
    # (variant, precision, the call timed, the call whose features --explore checks, or None)
    variants = [("plain eval", "fp32", lambda: model.encode(nchw), None)]
    folded = InferenceEncoder(model)
    variants.append(("folded channels-last", "fp32", lambda: folded(channels_last), None))
    folded_bf16 = InferenceEncoder(model, bf16=True)
    variants.append(("folded channels-last", "bf16", lambda: folded_bf16(channels_last), None))
    blocked_bf16 = None
    if name != "convae" and size % 2 == 0:  # the layout the GPU wants (NetConfig.encoder_layout), here too
        blocked = InferenceEncoder(model, layout="space_to_depth")
        variants.append(("folded space-to-depth", "fp32", lambda: blocked(channels_last), None))
        blocked_bf16 = InferenceEncoder(model, bf16=True, layout="space_to_depth")
        call = lambda: blocked_bf16(channels_last)  # noqa: E731
        variants.append(("folded space-to-depth", "bf16", call, call))
    # the frozen encoder as training calls it; on CUDA with Triton eager bf16 fuses each convolution's bias and ELU
    # (FrozenEncoder's fused_epilogue), whose features --explore checks against the folded encoder's: 0 apart
    aten = FrozenEncoder(folded_bf16, fused_epilogue=False)
    call = lambda: aten({"image": frames})  # noqa: E731
    variants.append(("transform (uint8 obs)", "bf16", call, call))
    transform = FrozenEncoder(folded_bf16, fused_epilogue=True)
    if transform.fused_epilogue:
        call = lambda: transform({"image": frames})  # noqa: E731
        variants.append(("transform (uint8 obs), fused epilogue", "bf16", call, call))
    if cfg.explore and name != "convae":
        variants += _explore_variants(folded_bf16, blocked_bf16, frames, channels_last, device, cfg)
    rows = []
    with torch.no_grad():
        reference = folded_bf16(channels_last) if cfg.explore else None
        for variant, precision, fn, features in variants:
            seconds, reps = timed(fn, device, cfg.min_seconds, warmup=2, min_reps=3)
            row = {"model": name, "measure": "encode", "variant": variant, "precision": precision, "N": batch,
                   "images/s": batch / seconds, "ms/batch": 1e3 * seconds, "reps": reps}
            if cfg.explore:
                row["max abs diff vs folded bf16"] = float((features() - reference).abs().max()) if features else ""
            rows.append(row)
    return rows


def _training_row(name: str, batch: int, device: torch.device, cfg: Config) -> dict:
    from gj_warp.sae import build_model

    torch.manual_seed(cfg.seed)
    size = cfg.image_size
    model = build_model(name, image_size=size).to(device).to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    frames = torch.rand(3 * batch, 3, size, size, device=device).contiguous(memory_format=torch.channels_last)
    triplet = frames.view(3, batch, 3, size, size)

    def step():
        loss, _ = model.loss(triplet)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    seconds, reps = timed(step, device, cfg.min_seconds, warmup=2, min_reps=3)
    return {"model": name, "measure": "train", "variant": "Adam step, SPEC §7 loss", "precision": "fp32",
            "N": batch, "images/s": 3 * batch / seconds, "ms/batch": 1e3 * seconds, "reps": reps,
            "triplets/s": batch / seconds}


def run(cfg: Config) -> list[dict]:
    """Encoder and training throughput rows for every model and batch size of cfg."""
    from gj_warp.sae import build_model

    device = torch.device(cfg.device)
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    cuda = device.type == "cuda"
    torch.backends.cudnn.benchmark = cfg.cudnn_benchmark
    batch_sizes = cfg.batch_sizes if cfg.batch_sizes is not None else ([256, 4096] if cuda else [256])
    train_batch = cfg.train_batch if cfg.train_batch is not None else (128 if cuda else 16)
    rows = []
    for name in cfg.models:
        torch.manual_seed(cfg.seed)
        model = build_model(name, image_size=cfg.image_size).to(device).eval()
        for batch in batch_sizes:
            rows += _encoder_rows(model, name, batch, device, cfg)
        if train_batch:
            rows.append(_training_row(name, train_batch, device, cfg))
        synchronize(device)
    for row in rows:
        row["device"] = device_name(device)
    return rows
