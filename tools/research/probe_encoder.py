"""How smooth and how informative frozen-encoder features are, per encoder and soft-argmax temperature scale.

    python tools/research/probe_encoder.py --encoders saev-24 --temperature-scales 1 2 4 8 16 --untrained
    python tools/research/probe_encoder.py --encoders saev-24 --temperature-scales 4 8 16 --fov-deg 53
    python tools/research/probe_encoder.py --encoders saev-small --image-size 96 --num-envs 16 --steps 200

One row per (encoder, scale): the jump ratio, the mean presence and the probe R² of gj_warp/sae/probe.py (its
docstring defines them), on the same frames for every row. --record SECTION writes the table into RESULTS.md.
"""

from __future__ import annotations

import datetime
import shlex
import sys
from dataclasses import dataclass

import torch
import tyro

from gj_warp.config import EnvConfig
from gj_warp.errors import ConfigError, GjWarpError
from gj_warp.results import git_commit, markdown_table, update_section
from gj_warp.sae import load_encoder
from gj_warp.sae.models import SAEV
from gj_warp.sae.probe import check_probe_flags, probe_encoder, render_probe_frames
from gj_warp.sae.transform import FrozenEncoder


@dataclass(frozen=True)
class ProbeArgs:
    encoders: tuple[str, ...] = ("saev-24",)
    """Shipped encoder names (gj_warp.sae.load_pretrained) or checkpoint paths."""
    temperature_scales: tuple[float, ...] = (1.0,)
    """Soft-argmax temperature scales to probe each SAEV or Finn encoder at (NetConfig.encoder_temperature_scale)."""
    untrained: bool = False
    """Add a row for an untrained SAEV of the frames' size (torch.manual_seed(0))."""
    image_size: int = 24
    fov_deg: float = EnvConfig.camera_fov_deg
    """The camera's field of view in degrees (EnvConfig.camera_fov_deg; the quick-camera preset's is 53)."""
    num_envs: int = 64
    steps: int = 400
    seed: int = 7
    """Seed of the frames' episodes."""
    threads: int = 1
    record: str = ""
    """Write the table into this section of RESULTS.md."""


def main() -> None:
    args = tyro.cli(ProbeArgs)
    check_probe_flags(args.num_envs, args.steps, args.image_size, args.threads, args.temperature_scales, args.record)
    torch.set_num_threads(args.threads)
    frames = render_probe_frames(args.num_envs, args.steps, args.image_size, args.seed, args.fov_deg)
    rows = []
    for name in args.encoders:
        model = load_encoder(name, "cpu")
        if model.image_size != args.image_size:
            raise ConfigError(f"encoder {name!r} takes {model.image_size}x{model.image_size} frames; pass "
                              f"--image-size {model.image_size}")
        scales = args.temperature_scales if hasattr(model, "temperature") else (1.0,)
        for scale in scales:
            encoder = FrozenEncoder(model, "cpu", temperature_scale=scale)
            rows.append({"encoder": name, "temperature scale": scale, **probe_encoder(encoder, frames)})
            print(rows[-1], flush=True)
    if args.untrained:
        torch.manual_seed(0)
        rows.append({"encoder": "untrained SAEV", "temperature scale": 1.0,
                     **probe_encoder(FrozenEncoder(SAEV(image_size=args.image_size).eval(), "cpu"), frames)})
    table = markdown_table(rows, columns=list(dict.fromkeys(key for row in rows for key in row)))
    print(table)
    if args.record:
        command = "python tools/research/probe_encoder.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        note = (f"### Frozen-encoder probe: {', '.join(args.encoders)}\n\n{args.num_envs} envs x {args.steps} steps of "
                f"{args.image_size}x{args.image_size} frames through a {args.fov_deg:g}° view (seed {args.seed}), half "
                "driven by sfm, half by random actions; the definitions are gj_warp/sae/probe.py's.")
        update_section("RESULTS.md", args.record, f"{note}\n\n{table}\n\nCommand: `{command.strip()}`  \n"
                                                  f"Run at {git_commit()}, {datetime.date.today()}.")


if __name__ == "__main__":
    try:
        main()
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")
