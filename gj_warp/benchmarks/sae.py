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

from gj_warp.benchmarks import synchronize, timed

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


def _encoder_rows(model, name: str, batch: int, device: torch.device, cfg: Config) -> list[dict]:
    from gj_warp.sae import FrozenEncoder, InferenceEncoder

    size = cfg.image_size
    generator = torch.Generator(device="cpu").manual_seed(cfg.seed)
    frames = torch.randint(0, 256, (batch, size, size, 3), dtype=torch.uint8, generator=generator).to(device)
    nchw = (frames.permute(0, 3, 1, 2).float() / 255.0).contiguous()
    channels_last = nchw.contiguous(memory_format=torch.channels_last)
    variants = [("plain eval", "fp32", lambda: model.encode(nchw))]
    folded = InferenceEncoder(model)
    variants.append(("folded channels-last", "fp32", lambda: folded(channels_last)))
    folded_bf16 = InferenceEncoder(model, bf16=True)
    variants.append(("folded channels-last", "bf16", lambda: folded_bf16(channels_last)))
    transform = FrozenEncoder(folded_bf16)
    variants.append(("transform (uint8 obs)", "bf16", lambda: transform({"image": frames})))
    rows = []
    for variant, precision, fn in variants:
        with torch.no_grad():
            seconds, reps = timed(fn, device, cfg.min_seconds, warmup=2, min_reps=3)
        rows.append({"model": name, "measure": "encode", "variant": variant, "precision": precision, "N": batch,
                     "images/s": batch / seconds, "ms/batch": 1e3 * seconds, "reps": reps})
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
    threads = torch.get_num_threads()
    for row in rows:
        row["device"] = torch.cuda.get_device_name(device) if cuda else f"cpu ({threads} threads)"
    return rows
