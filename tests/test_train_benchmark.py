"""The training benchmark at a tiny size: one row per preset, NAME@N sets the envs, bad names are clear."""

import re

import pytest

from gj_warp.benchmarks.train import Config, run
from gj_warp.errors import ConfigError
from gj_warp.ppo.presets import preset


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


def test_encoder_forms_reach_only_the_camera_presets(tmp_path):
    """'compiled' / 'eager' set NetConfig.encoder_compile on camera presets (the row says which), never on vector
    ones; 'eager-fused' turns the fused epilogue on (the row says so for a bf16 encoder, and where it did not run);
    'preset' keeps each preset's own; a form not in preset / eager / eager-fused / compiled is refused with them named."""
    from gj_warp.benchmarks.train import _configure, _encoder_form

    cfg = Config(presets=["quick", "quick-camera@4"], iterations=1, warmup=0, encoder_forms=["eager", "compiled"])
    assert not _configure(cfg, "quick", str(tmp_path), "compiled").net.encoder_compile
    camera = _configure(cfg, "quick-camera@4", str(tmp_path), "compiled")
    assert camera.net.encoder_compile and camera.env.num_envs == 4
    assert _encoder_form(camera.net) == ("bf16, compiled" if camera.net.encoder_bf16 else "fp32, compiled")
    assert not _configure(cfg, "quick-camera", str(tmp_path), "eager").net.encoder_compile
    assert _configure(Config(), "quick-camera", str(tmp_path)).net.encoder_compile  # the preset compiles
    assert not _configure(Config(), "camera_speed-saev-ff", str(tmp_path)).net.encoder_compile
    assert not _configure(cfg, "quick-camera@4", str(tmp_path), "eager").net.encoder_fused_epilogue
    fused = _configure(cfg, "quick-camera@4", str(tmp_path), "eager-fused", "bf16")
    assert fused.net.encoder_fused_epilogue and not fused.net.encoder_compile
    assert _encoder_form(fused.net) == "bf16, fused epilogue"
    assert _encoder_form(fused.net, "cpu") == "bf16, fused epilogue unavailable (ATen's ops)"  # what ran there
    assert _encoder_form(_configure(cfg, "quick-camera@4", str(tmp_path), "eager-fused", "fp32").net) == "fp32"
    refused = "--encoder-forms = ['jit']; allowed: one or more of preset, eager, eager-fused, compiled"
    with pytest.raises(ConfigError, match=re.escape(refused)):
        Config(encoder_forms=["jit"])


def test_profile_writes_what_took_the_time(tmp_path):
    """--profile DIR runs each row once more under torch.profiler and writes its operator tables to DIR/PRESET-FORM.txt
    (the timed row is the unprofiled run's)."""
    rows = run(Config(presets=["quick@8"], iterations=1, warmup=0, profile=str(tmp_path)))
    assert rows[0]["N"] == 8 and rows[0]["env-steps/s"] > 0
    text = (tmp_path / "quick-8-preset.txt").read_text()
    assert text.startswith("quick, 8 envs, on cpu: 256 env-steps in ")
    assert "by cpu_time_total:" in text and "by self_cpu_time_total (host work):" in text
    assert "aten::addmm" in text  # the networks' layers are among the operators


def test_encoder_precisions_set_bf16_on_camera_presets_only(tmp_path):
    """'bf16' / 'fp32' set NetConfig.encoder_bf16 on camera presets, never on vector ones; 'preset' keeps the preset's
    choice; a precision not in preset / bf16 / fp32 is refused with them named."""
    from gj_warp.benchmarks.train import _configure

    cfg = Config(presets=["quick", "quick-camera@4"], iterations=1, warmup=0, encoder_precisions=["bf16", "fp32"])
    assert not _configure(cfg, "quick", str(tmp_path), "preset", "bf16").net.encoder_bf16
    assert _configure(cfg, "quick-camera@4", str(tmp_path), "preset", "bf16").net.encoder_bf16
    assert not _configure(cfg, "quick-camera@4", str(tmp_path), "preset", "fp32").net.encoder_bf16
    own = preset("quick-camera").net.encoder_bf16
    assert _configure(cfg, "quick-camera@4", str(tmp_path), "preset", "preset").net.encoder_bf16 == own
    with pytest.raises(ConfigError, match=re.escape("--encoder-precisions = ['fp8']; allowed: one or more of preset, bf16, fp32")):
        Config(encoder_precisions=["fp8"])


def test_encoder_layouts_set_space_to_depth_on_camera_presets_only(tmp_path):
    """'space_to_depth' / 'direct' set NetConfig.encoder_layout on camera presets (the row says which), never on vector
    ones; a layout not in preset / direct / space_to_depth is refused with them named."""
    from gj_warp.benchmarks.train import _configure, _encoder_form

    cfg = Config(presets=["quick", "quick-camera@4"], encoder_layouts=["direct", "space_to_depth"])
    assert _configure(cfg, "quick", str(tmp_path), layout="space_to_depth").net.encoder_layout == "direct"
    blocked = _configure(cfg, "quick-camera@4", str(tmp_path), "eager", "fp32", "space_to_depth")
    assert blocked.net.encoder_layout == "space_to_depth" and _encoder_form(blocked.net) == "fp32, space-to-depth"
    assert _configure(cfg, "quick-camera@4", str(tmp_path), layout="direct").net.encoder_layout == "direct"
    refused = "--encoder-layouts = ['nchw']; allowed: one or more of preset, direct, space_to_depth"
    with pytest.raises(ConfigError, match=re.escape(refused)):
        Config(encoder_layouts=["nchw"])


def test_network_precisions_and_camera_layouts_reach_their_configs_and_rows(tmp_path):
    """'bf16' / 'fp32' set NetConfig.networks_bf16 on every preset; a camera layout sets EnvConfig.camera_layout on camera
    presets only; the rows name both (the render column resolves 'auto' as the renderer does); unknown values are
    refused with the allowed ones named."""
    from gj_warp.benchmarks.train import _configure

    cfg = Config(presets=["quick", "quick-camera@2"], iterations=1, warmup=0, network_precisions=["fp32", "bf16"],
                 camera_layouts=["preset", "column"])
    assert _configure(cfg, "quick", str(tmp_path), networks="bf16").net.networks_bf16
    assert not _configure(cfg, "quick", str(tmp_path), networks="fp32").net.networks_bf16
    assert _configure(cfg, "quick", str(tmp_path), render="column").env.camera_layout == "auto"  # vector: no renderer
    assert _configure(cfg, "quick-camera@2", str(tmp_path), render="column").env.camera_layout == "column"
    rows = run(Config(presets=["quick-camera@2"], iterations=1, warmup=0, network_precisions=["fp32", "bf16"],
                      camera_layouts=["preset", "column"]))
    assert all("networks" in row for row in rows), [row["env-steps/s"] for row in rows]  # a row that could not run
    assert [(row["networks"], row["render"]) for row in rows] == [("fp32", "strip"), ("bf16", "strip"),
                                                                  ("fp32", "column"), ("bf16", "column")]
    with pytest.raises(ConfigError, match=re.escape("--network-precisions = ['fp16']; allowed: one or more of preset, fp32, bf16")):
        Config(network_precisions=["fp16"])
    with pytest.raises(ConfigError, match=re.escape("--camera-layouts = ['tile']; allowed: one or more of preset, auto, pixel")):
        Config(camera_layouts=["tile"])


def test_updates_set_the_update_graph_and_say_why_a_row_cannot_run(tmp_path):
    """'graph' / 'eager' set TrainConfig.update_graph (the row says which update ran); where the update cannot be
    captured (here: no CUDA) a 'graph' row says why instead of a rate; an update not in preset / eager / graph is
    refused with them named."""
    from gj_warp.benchmarks.train import _configure

    assert not _configure(Config(), "quick", str(tmp_path), update="eager").update_graph
    assert _configure(Config(), "quick", str(tmp_path), update="graph").update_graph
    rows = run(Config(presets=["quick@8"], iterations=1, warmup=0, updates=["preset", "graph"]))
    assert rows[0]["update"] == "eager" and rows[0]["env-steps/s"] > 0  # the preset's default, eager on the CPU
    assert rows[1]["update"] == "graph" and rows[1]["N"] == 8
    assert rows[1]["env-steps/s"] == "not run: the update is captured only on CUDA, feed-forward, in one process"
    with pytest.raises(ConfigError, match=re.escape("--updates = ['jit']; allowed: one or more of preset, eager, graph")):
        Config(updates=["jit"])


def test_rollouts_set_the_rollout_graph_and_say_why_a_row_cannot_run(tmp_path):
    """'graph' / 'eager' set TrainConfig.rollout_graph (the row says which rollout ran); where the rollout step cannot
    be captured (here: no CUDA) a 'graph' row says why instead of a rate; a form not in preset / eager / graph is
    refused with them named."""
    from gj_warp.benchmarks.train import _configure

    assert not _configure(Config(), "quick", str(tmp_path), rollout="eager").rollout_graph
    assert _configure(Config(), "quick", str(tmp_path), rollout="graph").rollout_graph
    rows = run(Config(presets=["quick@8"], iterations=1, warmup=0, rollouts=["eager", "graph"]))
    assert rows[0]["rollout"] == "eager" and rows[0]["env-steps/s"] > 0
    assert rows[1]["rollout"] == "graph" and rows[1]["N"] == 8
    assert rows[1]["env-steps/s"] == "not run: the rollout is captured only on CUDA, in one process"
    with pytest.raises(ConfigError, match=re.escape("--rollouts = ['jit']; allowed: one or more of preset, eager, graph")):
        Config(rollouts=["jit"])
