"""The frozen encoder as an observation transform on the env's camera observations."""

import re

import pytest
import torch

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.errors import ConfigError
from gj_warp.sae import SAEV, ConvAE, FrozenEncoder
from gj_warp.sae.transform import images_to_network
from conftest import needs_cuda_triton


@pytest.fixture(scope="module")
def saev():
    torch.manual_seed(0)
    return SAEV().eval()


def camera_env(obs_mode: str, device: str = "cpu") -> GroupJoinEnv:
    return GroupJoinEnv(EnvConfig(num_envs=3, obs_mode=obs_mode, episode_steps=20), device=device)


def test_network_form_is_a_channels_last_view_scaled_to_unit_range():
    """uint8 NHWC -> float NCHW in [0, 1] whose memory is channels-last (no reordering copy)."""
    images = torch.randint(0, 256, (2, 5, 7, 3), dtype=torch.uint8)
    x = images_to_network(images)
    assert x.shape == (2, 3, 5, 7) and x.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(x, images.permute(0, 3, 1, 2).float() / 255.0)


def test_camera_observations_become_the_model_features(saev):
    """On a camera env the transform gives (N, 48) features equal to model.encode of the frames."""
    env = camera_env("camera")
    obs, _ = env.reset(seed=3)
    obs, *_ = env.step(torch.zeros(3, 2))
    transform = FrozenEncoder.for_env(saev, env)
    assert (transform.feature_dim, transform.speed_dim, transform.output_dim) == (48, 0, 48)
    features = transform(obs)
    assert features.shape == (3, 48) and features.device == env.device and not features.requires_grad
    with torch.no_grad():
        expected = saev.encode(obs["image"].permute(0, 3, 1, 2).float() / 255.0)
    torch.testing.assert_close(features, expected, rtol=1e-4, atol=2e-5)
    assert transform.single_observation_space.shape == (48,)


def test_camera_speed_appends_the_two_speeds(saev):
    """camera_speed gives (N, 50): the features, then forward and sideways speed unchanged."""
    env = camera_env("camera_speed")
    env.reset(seed=1)
    for _ in range(5):
        obs, *_ = env.step(torch.ones(3, 2))
    transform = FrozenEncoder.for_env(saev, env)
    out = transform(obs)
    assert out.shape == (3, 50) and transform.speed_dim == 2
    torch.testing.assert_close(out[:, 48:], obs["speed"])
    torch.testing.assert_close(out[:, :48], FrozenEncoder(saev)({"image": obs["image"]}))
    assert obs["speed"].abs().max() > 0  # the speeds checked are not all zero


def test_convae_code_transform():
    """A ConvAE transform gives its 512-D code."""
    model = ConvAE(image_size=24).eval()
    images = torch.randint(0, 256, (4, 24, 24, 3), dtype=torch.uint8)
    out = FrozenEncoder(model)({"image": images})
    with torch.no_grad():
        torch.testing.assert_close(out, model.encode(images_to_network(images)), rtol=1e-4, atol=1e-5)


def test_bad_observations_are_clear_errors(saev):
    """Wrong dtype, wrong size, no image, no speed, a vector env: each error says what was expected."""
    transform = FrozenEncoder(saev, obs_mode="camera_speed")
    images = torch.zeros(2, 96, 96, 3, dtype=torch.uint8)
    with pytest.raises(ConfigError, match=re.escape("expects obs['image'] as uint8 (N, 96, 96, 3); got (2, 96, 96, 3) torch.float32")):
        transform({"image": images.float(), "speed": torch.zeros(2, 2)})
    with pytest.raises(ConfigError, match=re.escape("expects obs['image'] as uint8 (N, 96, 96, 3); got (2, 64, 64, 3) torch.uint8")):
        transform({"image": images[:, :64, :64], "speed": torch.zeros(2, 2)})
    with pytest.raises(ConfigError, match=re.escape("expects an obs dict with key 'image'; got Tensor")):
        transform(images)
    with pytest.raises(ConfigError, match=re.escape("(obs_mode='camera_speed') expects obs['speed'] of shape (N, 2); got NoneType")):
        transform({"image": images})
    with pytest.raises(ConfigError, match=re.escape("FrozenEncoder needs a camera env; env.config.obs_mode = 'vector'")):
        FrozenEncoder.for_env(saev, GroupJoinEnv(EnvConfig(num_envs=1), device="cpu"))
    with pytest.raises(ConfigError, match=re.escape("obs_mode = 'image' is not allowed")):
        FrozenEncoder(saev, obs_mode="image")


def test_ppo_transform_runs_the_encoder_in_bf16_when_asked(saev, tmp_path):
    """NetConfig.encoder_bf16 reaches the frozen encoder: features near the float32 ones, not equal to them."""
    from gj_warp.ppo.config import NetConfig
    from gj_warp.ppo.observations import make_observation_transform
    from gj_warp.sae import save_checkpoint

    path = tmp_path / "saev.pt"
    save_checkpoint(path, saev)
    env = camera_env("camera")
    obs, _ = env.reset(seed=2)
    plain = make_observation_transform(env, NetConfig(encoder=str(path)))
    bf16 = make_observation_transform(env, NetConfig(encoder=str(path), encoder_bf16=True))
    assert bf16.description.endswith("(bf16)") and not plain.description.endswith("(bf16)")
    a, b = plain(obs), bf16(obs)
    assert a.dtype == b.dtype == torch.float32 and not torch.equal(a, b)
    torch.testing.assert_close(b, a, rtol=0.0, atol=0.05)  # x, y in [-1, 1]: bf16 keeps them within a few %


def test_ppo_transform_scales_the_encoder_temperature_when_asked(saev, tmp_path):
    """NetConfig.encoder_temperature_scale reaches the frozen encoder: the features of the model with k·α."""
    from gj_warp.ppo.config import NetConfig
    from gj_warp.ppo.observations import make_observation_transform
    from gj_warp.sae import save_checkpoint

    path = tmp_path / "saev.pt"
    save_checkpoint(path, saev)
    env = camera_env("camera_speed")
    obs, _ = env.reset(seed=2)
    scaled = make_observation_transform(env, NetConfig(encoder=str(path), encoder_temperature_scale=8.0))
    assert scaled.description.endswith("(temperature x8)")
    reference = SAEV()
    reference.load_state_dict(saev.state_dict())
    with torch.no_grad():
        reference.temperature.mul_(8.0)
    expected = FrozenEncoder.for_env(reference.eval(), env)(obs)
    torch.testing.assert_close(scaled(obs), expected, rtol=1e-4, atol=2e-5)
    with pytest.raises(ConfigError) as err:
        NetConfig(encoder_temperature_scale=0.0)
    assert str(err.value) == "NetConfig.encoder_temperature_scale = 0.0 is out of range; allowed: (0, 1000]"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_encoder_on_the_cpu_for_a_cuda_env(saev):
    """A CPU encoder on a CUDA env copies explicitly and returns features on the env's device."""
    env = camera_env("camera", device="cuda")
    obs, _ = env.reset(seed=0)
    on_cpu = FrozenEncoder.for_env(saev, env, device="cpu")
    on_gpu = FrozenEncoder.for_env(saev, env)
    assert on_cpu.device.type == "cpu" and on_gpu.device.type == "cuda"
    a, b = on_cpu(obs), on_gpu(obs)
    assert a.device == b.device == env.device
    torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4)


def test_a_compiled_encoder_gives_the_eager_features():
    """NetConfig.encoder_compile runs saev-24 through torch.compile with the eager features, float32 and bf16,
    at the rollout's batch size and a smaller one (a truncation bootstrap's); in bf16 it compiles the frames'
    conversion with the encoder, and its features are bit for bit those of the encoder compiled alone."""
    from torch._dynamo.eval_frame import OptimizedModule

    from gj_warp.ppo.config import NetConfig
    from gj_warp.ppo.observations import make_observation_transform

    env = GroupJoinEnv(EnvConfig(num_envs=5, obs_mode="camera_speed", episode_steps=20, camera_width=24,
                                 camera_height=24), device="cpu")
    env.reset(seed=1)
    obs, *_ = env.step(torch.full((5, 2), 0.5))
    for bf16, atol in ((False, 1e-5), (True, 2e-2)):
        eager = make_observation_transform(env, NetConfig(encoder="saev-24", encoder_bf16=bf16))
        compiled = make_observation_transform(env, NetConfig(encoder="saev-24", encoder_bf16=bf16,
                                                             encoder_compile=True))
        assert compiled._encode.compiled and not eager._encode.compiled
        assert compiled._encode.takes_frames == bf16
        assert isinstance(compiled._encode._forward, OptimizedModule) != bf16  # in bf16 a compiled function
        assert compiled.description.endswith("(bf16, compiled)" if bf16 else "(compiled)")
        for n in (5, 2):
            part = {key: value[:n] for key, value in obs.items()}
            torch.testing.assert_close(compiled(part), eager(part), rtol=0.0, atol=atol)
        if bf16:
            alone = torch.compile(compiled._encode.encoder)
            with torch.no_grad():
                features = alone(images_to_network(obs["image"]))
            assert torch.equal(compiled(obs)[:, :-2], features)


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda", marks=needs_cuda_triton)])
def test_the_compiled_encoder_path_takes_the_eager_paths_actions(device):
    """quick-camera's recurrent policy acting through the compiled encoder, or the space-to-depth one, takes the eager
    direct path's actions at every step of a rollout from env frames (float32; on CUDA within TF32 rounding)."""
    import dataclasses

    from gj_warp.ppo.networks import Agent
    from gj_warp.ppo.normalizer import IdentityNormalizer
    from gj_warp.ppo.observations import make_observation_transform
    from gj_warp.ppo.policy import LearnedPolicy
    from gj_warp.ppo.presets import preset

    net = dataclasses.replace(preset("quick-camera").net, encoder_bf16=False, encoder_compile=False)
    env = GroupJoinEnv(EnvConfig(num_envs=4, obs_mode="camera_speed", episode_steps=40, camera_width=24,
                                 camera_height=24), device=device)
    paths = [make_observation_transform(env, dataclasses.replace(net, encoder_compile=c, encoder_layout=layout))
             for c, layout in ((False, "direct"), (True, "direct"), (False, "space_to_depth"))]
    assert paths[2].description.endswith("(space-to-depth, temperature x8)")
    torch.manual_seed(0)
    agent = Agent(paths[0].input_dim, 2, net, speed_dim=paths[0].speed_dim).to(env.device)
    # the trained policy's head starts at gain 0.01, under which any features would give near-zero actions
    torch.nn.init.orthogonal_(agent.policy.head.weight, 3.0)
    policies = [LearnedPolicy(agent, IdentityNormalizer(p.input_dim, env.device), p, 4, env.device) for p in paths]
    atol = 1e-4 if device == "cpu" else 1e-2
    obs, _ = env.reset(seed=2)
    spread = 0.0
    for _ in range(12):
        eager, compiled, blocked = (policy(obs) for policy in policies)
        torch.testing.assert_close(compiled, eager, rtol=0.0, atol=atol)
        torch.testing.assert_close(blocked, eager, rtol=0.0, atol=atol)
        spread = max(spread, float(eager.std(0).max()))
        obs, *_ = env.step(eager)
    assert spread > 0.05  # the actions depend on what each env sees, so wrong features would move them


def test_a_compiled_encoder_without_a_cpp_compiler_is_a_clear_error(saev):
    """encoder_compile on a CPU with no C++ compiler is refused when the transform is built, naming what is missing."""
    import torch._inductor.config as inductor_config

    # torch's own patch, not monkeypatch.setattr: undoing that on inductor's config proxy deleted cpp.cxx, and every
    # later torch.compile on the CPU in the process found no C++ compiler (test_train_benchmark's camera rows failed)
    with inductor_config.patch({"cpp.cxx": ("/nonexistent/g++",)}), pytest.raises(ConfigError) as err:
        FrozenEncoder(saev, "cpu", compile=True)
    assert str(err.value) == ("NetConfig.encoder_compile needs a C++ compiler (g++ or clang++ on the PATH, or CXX) for "
                              "torch.compile on cpu, and none was found; install it or pass --net.no-encoder-compile")


def test_the_compile_check_still_answers_where_torch_moved_its_helpers(monkeypatch, tmp_path):
    """Without torch's private helpers (a torch release that moved them) the compile check falls back to public
    answers: a C++ compiler named by CXX or found on the PATH, and an importable triton package."""
    import sys

    from gj_warp.sae import epilogue, transform

    monkeypatch.setitem(sys.modules, "torch._inductor.cpp_builder", None)  # None in sys.modules: ImportError
    monkeypatch.setitem(sys.modules, "torch.utils._triton", None)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CXX", raising=False)
    assert not transform._has_cpp_compiler()
    with pytest.raises(ConfigError, match=r"^NetConfig.encoder_compile needs a C\+\+ compiler "):
        transform.check_compile_backend(torch.device("cpu"))
    compiler = tmp_path / "g++"
    compiler.write_text("#!/bin/sh\n")
    compiler.chmod(0o755)
    assert transform._has_cpp_compiler()
    transform.check_compile_backend(torch.device("cpu"))

    monkeypatch.setattr(epilogue.importlib.util, "find_spec", lambda name: None)
    assert not epilogue.has_triton()
    with pytest.raises(ConfigError, match=r"^NetConfig.encoder_compile needs Triton \(the triton package\) "):
        transform.check_compile_backend(torch.device("cuda"))
    monkeypatch.setattr(epilogue.importlib.util, "find_spec", lambda name: object() if name == "triton" else None)
    assert epilogue.has_triton()


@needs_cuda_triton
@pytest.mark.parametrize("layout", ["direct", "space_to_depth"])
def test_the_compiled_bf16_encoder_takes_frames_with_its_features_on_cuda(layout):
    """On CUDA too, saev-small compiled in bf16 with the frames' conversion gives, bit for bit, the features of the
    same encoder compiled alone on the converted frames (64 envs of 96² camera_speed frames)."""
    from gj_warp.ppo.config import NetConfig
    from gj_warp.ppo.observations import make_observation_transform

    env = GroupJoinEnv(EnvConfig(num_envs=64, obs_mode="camera_speed", episode_steps=20), device="cuda")
    env.reset(seed=2)
    obs, *_ = env.step(torch.full((64, 2), 0.5, device="cuda"))
    transform = make_observation_transform(env, NetConfig(encoder="saev-small", encoder_bf16=True, encoder_compile=True,
                                                          encoder_layout=layout))
    assert transform._encode.takes_frames
    alone = torch.compile(transform._encode.encoder)
    with torch.no_grad():
        features = alone(images_to_network(obs["image"]))
    assert torch.equal(transform(obs)[:, :-2], features)


def test_the_encoder_settings_travel_whole_from_the_net_config():
    """NetConfig.encoder_settings carries its five encoder_* fields as one EncoderSettings, which for_env takes."""
    from gj_warp.ppo.config import NetConfig
    from gj_warp.sae.transform import EncoderSettings

    net = NetConfig(encoder_bf16=True, encoder_compile=True, encoder_temperature_scale=2.0,
                    encoder_layout="space_to_depth", encoder_fused_epilogue=False)
    assert net.encoder_settings == EncoderSettings(bf16=True, compile=True, temperature_scale=2.0,
                                                   layout="space_to_depth", fused_epilogue=False)
    assert NetConfig().encoder_settings == EncoderSettings()


def test_the_missing_compiler_test_leaves_torchs_compiler_setting_as_it_found_it(saev):
    """After the no-compiler test, inductor's cpp.cxx is what it was and a C++ compiler is found again where one was."""
    import torch._inductor.config as inductor_config

    from gj_warp.sae import transform

    before, found = inductor_config.cpp.cxx, transform._has_cpp_compiler()
    test_a_compiled_encoder_without_a_cpp_compiler_is_a_clear_error(saev)
    assert inductor_config.cpp.cxx == before and transform._has_cpp_compiler() == found
