"""The rollout step as a captured CUDA graph (TrainConfig.rollout_graph): GroupJoinEnv.step_on_device is step()'s
device work, the capturable step trains exactly as the plain one (on the CPU, and replayed as a graph on CUDA), and
where it is captured."""

import dataclasses
import re

import pytest
import torch

import gj_warp.ppo.trainer as trainer_module
from gj_warp.config import EnvConfig
from gj_warp.env import GroupJoinEnv
from gj_warp.errors import ActionError, ConfigError
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.config import NetConfig, TrainConfig
from gj_warp.ppo.cuda_graph import CapturedCall
from gj_warp.ppo.presets import preset
from gj_warp.ppo.run_dir import check_resume_config
from gj_warp.ppo.run_log import read_metrics, without_timing
from gj_warp.ppo.trainer import train
from conftest import needs_cuda_triton


needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


def outputs(result) -> list[torch.Tensor]:
    """step()'s return value flattened to tensors, cloned (the env overwrites its buffers every step)."""
    obs, reward, terminated, truncated, info = result
    tensors = list(obs.values()) if isinstance(obs, dict) else [obs]
    final = info["final_obs"]
    tensors += list(final.values()) if isinstance(final, dict) else [final]
    tensors += [reward, terminated, truncated, info["episode_return"], info["episode_length"], info["episode_success"],
                *info["reward_terms"].values(), *info["final_state"].values()]
    return [t.clone() for t in tensors]


@pytest.mark.parametrize("obs_mode", ["vector", "camera_speed"])
def test_step_on_device_is_step(obs_mode):
    """Two envs of one seed, 8-step episodes, 20 steps of the same random actions: step_on_device returns what step()
    does, bit for bit, through truncations and auto-resets (camera frames and final frames too)."""
    config = EnvConfig(num_envs=3, episode_steps=8, obs_mode=obs_mode, camera_width=16, camera_height=16)
    plain, device_only = GroupJoinEnv(config), GroupJoinEnv(config)
    plain.reset(seed=4)
    device_only.reset(seed=4)
    actions = torch.rand(20, 3, 2, generator=torch.Generator().manual_seed(0)) * 2.0 - 1.0
    truncations = 0
    for step in range(20):
        result = plain.step(actions[step])
        truncations += int(result[3].sum())
        for x, y in zip(outputs(result), outputs(device_only.step_on_device(actions[step]))):
            assert torch.equal(x, y), step
    assert truncations >= 3  # at steps 8 and 16, in every env that had not joined
    plain.close()
    device_only.close()


def test_step_on_device_checks_actions_on_the_host():
    """step_on_device refuses actions of the wrong shape with step()'s message, and a NaN action on the CPU too."""
    env = GroupJoinEnv(EnvConfig(num_envs=2))
    with pytest.raises(ActionError, match=re.escape("actions must have shape (2, 2); got (3, 2)")):
        env.step_on_device(torch.zeros(3, 2))
    with pytest.raises(ActionError, match=re.escape("actions must be finite; 1 of 2 envs got NaN or inf")):
        env.step_on_device(torch.tensor([[0.0, 0.0], [float("nan"), 0.0]]))
    env.close()


def test_rollout_is_captured_only_where_a_graph_can_run():
    """rollout_graph (on by default) captures on CUDA in one process, an LSTM's too; on the CPU or data-parallel the
    same step runs eagerly; a non-bool is a ConfigError; a resume may switch it."""
    assert TrainConfig(device="cuda").captures_rollout and TrainConfig(device="cuda:1").captures_rollout
    assert TrainConfig(device="cuda", net=NetConfig(lstm_size=8)).captures_rollout
    assert not TrainConfig(device="cuda", rollout_graph=False).captures_rollout
    assert not TrainConfig().captures_rollout  # the CPU
    assert not TrainConfig(device="cuda", distributed=True).captures_rollout
    with pytest.raises(ConfigError, match=re.escape("TrainConfig.rollout_graph must be a bool, got 1")):
        TrainConfig(rollout_graph=1)
    saved = TrainConfig(device="cuda")
    check_resume_config(saved.replace(rollout_graph=False), saved)


class CountingCall(CapturedCall):
    """CapturedCall that remembers its instances, so a test can see what the trainer captured."""

    made: list = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        CountingCall.made.append(self)


class EagerCall(CountingCall):
    """CountingCall that never captures: the capturable function, run eagerly (what the CPU can run of the graph)."""

    def __init__(self, fn, capture, **kwargs):
        super().__init__(fn, False, **kwargs)


def rollout_call():
    (call,) = [made for made in CountingCall.made if made.fn.__name__ == "rollout_step"]
    return call


def quick_config(tmp_path, name: str, lstm: int = 0, **fields) -> TrainConfig:
    """quick at 8 envs and 40-step episodes (truncations inside every 32-step rollout after the first), 4 iterations,
    the first two envs' episodes logged; with ``lstm`` its networks end in LSTMs of that size (sequences of 16)."""
    base = preset("quick")
    if lstm:
        base = base.replace(net=dataclasses.replace(base.net, lstm_size=lstm), ppo=dataclasses.replace(base.ppo, seq_len=16))
    return base.replace(env=base.env.replace(num_envs=8, episode_steps=40), total_steps=4 * 8 * base.ppo.num_steps,
                        out=str(tmp_path / name), progress=False, best_every=0, log_episodes=2, log_every=2, **fields)


def run_summary(result):
    """The final weights and the metrics rows without timing, and the episode log's counts."""
    return (load_checkpoint(result.run_dir)["agent"], without_timing(read_metrics(result.run_dir)),
            result.last_metrics["episode_log"])


def assert_same_runs(a, b):
    for name, tensor in a[0].items():
        assert torch.equal(b[0][name], tensor), name
    assert a[1] == b[1] and a[2] == b[2]


@pytest.mark.parametrize("lstm", [0, 8])
def test_capturable_rollout_step_trains_as_the_plain_step_on_the_cpu(tmp_path, monkeypatch, lstm):
    """The step the graph would capture (env.step_on_device into the env's own buffers, the storage rows at a device
    counter, the carry and its LSTM states in place), run eagerly on the CPU: the same weights, metrics and episode log
    as env.step(), bit for bit, through truncation bootstraps and the recorder."""
    steps_on_device = []
    real = GroupJoinEnv.step_on_device
    monkeypatch.setattr(GroupJoinEnv, "step_on_device", lambda env, a: steps_on_device.append(1) or real(env, a))
    plain = run_summary(train(quick_config(tmp_path, "plain", lstm, rollout_graph=False)))
    assert not steps_on_device
    monkeypatch.setattr(TrainConfig, "captures_rollout", property(lambda cfg: cfg.rollout_graph))
    monkeypatch.setattr(trainer_module, "CapturedCall", EagerCall)
    CountingCall.made.clear()
    capturable = run_summary(train(quick_config(tmp_path, "capturable", lstm)))
    assert len(steps_on_device) == 4 * 32 and rollout_call().calls == 4 * 32
    assert sum(row["episodes"] for row in plain[1]) >= 8 and plain[2]["written"] > 0
    assert_same_runs(plain, capturable)


@needs_cuda
@pytest.mark.parametrize("lstm", [0, 8])
def test_captured_rollout_trains_the_vector_env_exactly(tmp_path, monkeypatch, lstm):
    """quick on CUDA, feed-forward and with LSTMs: the rollout step replayed as a CUDA graph (its random actions from
    the trainer's generator) gives the eager step's weights, metrics and episode log, bit for bit."""
    monkeypatch.setattr(trainer_module, "CapturedCall", CountingCall)
    runs = []
    for captured in (False, True):
        CountingCall.made.clear()
        runs.append(run_summary(train(quick_config(tmp_path, str(captured), lstm, device="cuda", rollout_graph=captured))))
        assert rollout_call().captured == captured
    assert_same_runs(*runs)


@needs_cuda
@pytest.mark.parametrize("variant", ["preset", pytest.param("compiled", marks=needs_cuda_triton),
                                     pytest.param("fast", marks=needs_cuda_triton)])
def test_captured_rollout_trains_the_camera_preset_exactly(tmp_path, monkeypatch, variant):
    """camera_speed-saev-ff with its own networks and frozen encoder (compiled, in space-to-depth layout; fast: that
    too with bf16 networks and the column renderer), 16 envs of 80-step episodes for 3 iterations: rendering, encoding
    and acting as one CUDA graph per step ends with the eager step's weights and metrics, bit for bit."""
    monkeypatch.setattr(trainer_module, "CapturedCall", CountingCall)
    base = preset("camera_speed-saev-ff")
    net, env = base.net, base.env.replace(num_envs=16, episode_steps=80)
    if variant != "preset":
        net = dataclasses.replace(net, encoder_compile=True, encoder_layout="space_to_depth",
                                  networks_bf16=variant == "fast")
    if variant == "fast":
        env = env.replace(camera_layout="column")
    runs = []
    for captured in (False, True):
        CountingCall.made.clear()
        cfg = base.replace(env=env, net=net, device="cuda",
                           total_steps=3 * 16 * base.ppo.num_steps, rollout_graph=captured,
                           out=str(tmp_path / f"{captured}"), progress=False, best_every=0)
        result = train(cfg)
        assert rollout_call().captured == captured
        runs.append((load_checkpoint(result.run_dir)["agent"], without_timing(read_metrics(result.run_dir)), None))
    assert sum(row["episodes"] for row in runs[0][1]) >= 16  # the 80-step episodes were truncated in iteration 2
    assert_same_runs(*runs)


def test_storage_writes_a_row_by_step_or_by_device_counter():
    """RolloutStorage.write puts each row at step 2 alike from the int 2 and from the tensor [2] (the captured step's
    counter), leaves the other steps alone, and skips raw_inputs when the storage keeps none."""
    from gj_warp.ppo.storage import RolloutStorage

    by_int, by_tensor = (RolloutStorage(4, 3, 2, 2, torch.device("cpu"), keep_raw=False) for _ in range(2))
    rows = {"inputs": torch.arange(6.0).reshape(3, 2), "values": torch.tensor([1.0, 2.0, 3.0]),
            "raw_inputs": torch.ones(3, 2)}
    by_int.write(2, **rows)
    by_tensor.write(torch.tensor([2]), **rows)
    for storage in (by_int, by_tensor):
        assert torch.equal(storage.inputs[2], rows["inputs"]) and torch.equal(storage.values[2], rows["values"])
        assert storage.inputs[[0, 1, 3]].abs().sum() == 0 and storage.values[[0, 1, 3]].abs().sum() == 0
        assert storage.raw_inputs is None
