"""The training benchmark at a tiny size: one row per preset, NAME@N sets the envs, bad names are clear."""

import re

import pytest

from gj_warp.benchmarks.train import Config, run
from gj_warp.errors import ConfigError


def test_rows_per_preset_and_env_override():
    """quick and quick@16 each give a timed row; @16 runs 16 envs; rollout share is a fraction."""
    rows = run(Config(presets=["quick", "quick@16"], iterations=1, warmup=1))
    assert [r["preset"] for r in rows] == ["quick", "quick@16"]
    assert rows[0]["N"] == 128 and rows[1]["N"] == 16
    for row in rows:
        assert row["env-steps/s"] > 0 and 0.0 < row["rollout share"] < 1.0 and row["iterations timed"] == 1


def test_bad_env_override_names_the_expected_form():
    """quick@many is refused with the NAME@N form in the message."""
    with pytest.raises(ConfigError, match=re.escape("preset quick@many: expected NAME@N with N a positive number of envs")):
        run(Config(presets=["quick@many"], iterations=1, warmup=0))
