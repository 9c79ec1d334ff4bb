"""The frozen-encoder probe (gj_warp/sae/probe.py): the jump ratio by hand, the probe on planted features, a tiny run."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from gj_warp.errors import ConfigError
from gj_warp.sae import SAEV, FrozenEncoder
from gj_warp.sae.probe import TARGETS, jump_ratio, probe_encoder, probe_r2, render_probe_frames

REPO = Path(__file__).resolve().parent.parent


def test_jump_ratio_by_hand_and_across_an_episode_end():
    """Features 0, 0, 1, 1 (std 0.577): the one step of 1.732 standard deviations gives (3 / 3) / 2 = 0.5, and 0
    when that step is an episode's end."""
    features = torch.tensor([0.0, 0.0, 1.0, 1.0]).view(4, 1, 1)
    no_end = torch.zeros(4, 1, dtype=torch.bool)
    assert jump_ratio(features, no_end) == pytest.approx(0.5, rel=1e-5)
    ends_at_1 = no_end.clone()
    ends_at_1[1] = True
    assert jump_ratio(features, ends_at_1) == pytest.approx(0.0, abs=1e-9)
    alternating = torch.tensor([0.0, 1.0, 0.0, 1.0]).view(4, 1, 1)
    assert jump_ratio(alternating, no_end) == pytest.approx(1.5, rel=1e-5)  # every step 1.732 std: 3 / 2


def test_the_probe_finds_planted_targets_and_not_noise():
    """Features that hold the targets (plus noise) give R² near 1 on held-out envs; pure noise gives about 0."""
    g = torch.Generator().manual_seed(0)
    targets = torch.rand(60, 8, 3, generator=g)
    planted = torch.cat([targets * 3.0 + 0.01 * torch.randn(60, 8, 3, generator=g),
                         torch.randn(60, 8, 5, generator=g)], dim=2)
    assert probe_r2(planted, targets, fit_envs=6, iterations=400).min() > 0.9
    assert probe_r2(torch.randn(60, 8, 8, generator=g), targets, fit_envs=6, iterations=400).max() < 0.2


def test_a_tiny_probe_of_an_untrained_saev():
    """render_probe_frames renders (T, N) frames with their facts, through the view it is given; probe_encoder returns
    one finite row per encoder."""
    frames = render_probe_frames(num_envs=4, steps=6, image_size=24, seed=1)
    assert frames.images.shape == (6, 4, 24, 24, 3) and frames.images.dtype == torch.uint8
    assert frames.targets.shape == (6, 4, 3) and frames.done.shape == (6, 4)
    assert (frames.targets[..., 0] > 0).all()  # the robot faces the group centre, so it is always ahead
    torch.manual_seed(0)
    row = probe_encoder(FrozenEncoder(SAEV(image_size=24).eval(), "cpu"), frames)
    assert list(row) == ["jump ratio", "mean presence", *(f"R² {t}" for t in TARGETS)]
    assert all(torch.isfinite(torch.tensor(v)) for v in row.values()) and row["jump ratio"] >= 0.0
    wide = render_probe_frames(num_envs=4, steps=6, image_size=24, seed=1, fov_deg=53.0)
    assert torch.equal(wide.targets, frames.targets)  # the same episodes: no action depends on the frames
    assert not torch.equal(wide.images, frames.images)  # seen through a wider view
    with pytest.raises(ConfigError) as err:
        render_probe_frames(num_envs=2, steps=6)
    assert str(err.value) == "the probe needs at least 4 envs (some to fit, some to test) and 2 steps; got 2 and 6"


def test_the_probe_script_prints_one_row_per_scale(tmp_path):
    """tools/research/probe_encoder.py tabulates saev-24 at each temperature scale; a frame size the encoder does not take
    is one clear error line."""
    script = str(REPO / "tools" / "research" / "probe_encoder.py")
    done = subprocess.run([sys.executable, script, "--num-envs", "4", "--steps", "4", "--temperature-scales", "1", "8"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    table = [line for line in done.stdout.splitlines() if line.startswith("| saev-24 |")]
    assert [line.split(" | ")[1] for line in table] == ["1", "8"]
    bad = subprocess.run([sys.executable, script, "--image-size", "32", "--num-envs", "4", "--steps", "2"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert bad.returncode == 1
    assert bad.stderr.strip().splitlines()[-1] == ("error: ConfigError: encoder 'saev-24' takes 24x24 frames; "
                                                   "pass --image-size 24")


@pytest.mark.parametrize("flags,expected", [
    (dict(threads=0), "--threads = 0 is out of range; allowed: integers in [1, 1,024]"),
    (dict(num_envs=2), "--num-envs = 2 is out of range; allowed: integers in [4, 65,536]"),
    (dict(num_envs=4096, steps=100000), "--num-envs 4096 x --steps 100000 frames of 24x24 need 659.2 GiB at once; "
                                        "allowed: 4 GiB (fewer envs or steps)"),
    (dict(temperature_scales=(1.0, float("nan"))), "--temperature-scales [1.0, nan]: each must be a finite number"),
    (dict(record="../x"), "--record '../x': a RESULTS.md section name is letters, digits, '_', '.', '-'"),
])
def test_probe_flags_out_of_range_are_refused_before_rendering(flags, expected):
    """check_probe_flags refuses zero threads, too few envs, frames past 4 GiB, NaN scales and bad sections."""
    from gj_warp.sae.probe import check_probe_flags

    args = {**dict(num_envs=64, steps=400, image_size=24, threads=1, temperature_scales=(1.0,), record=""), **flags}
    with pytest.raises(ConfigError, match=re.escape(expected)):
        check_probe_flags(**args)


def test_probe_encoder_script_names_a_bad_flag_in_one_line():
    """tools/research/probe_encoder.py --threads 0: one ConfigError line, exit 1 (was torch's RuntimeError traceback)."""
    done = subprocess.run([sys.executable, str(Path(__file__).resolve().parent.parent / "tools" / "research" / "probe_encoder.py"),
                           "--threads", "0"], capture_output=True, text=True, timeout=300, check=False)
    lines = [line for line in done.stderr.splitlines() if line.strip() and not line.startswith("Warp CUDA")]
    assert done.returncode == 1 and lines == [
        "error: ConfigError: --threads = 0 is out of range; allowed: integers in [1, 1,024]"], done.stderr
