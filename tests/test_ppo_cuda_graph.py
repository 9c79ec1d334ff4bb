"""The PPO update as a captured CUDA graph (TrainConfig.update_graph): the same training as the eager update, the
NaN guard still naming the minibatch, and where it is captured."""

import dataclasses
import re

import pytest
import torch

import gj_warp.ppo.trainer as trainer_module
from gj_warp.errors import ConfigError, TrainingError
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.config import NetConfig, TrainConfig
from gj_warp.ppo.cuda_graph import CapturedCall
from gj_warp.ppo.nan_guard import NanGuard
from gj_warp.ppo.run_dir import check_resume_config
from gj_warp.ppo.run_log import read_metrics, without_timing
from gj_warp.ppo.trainer import train

from point_env import PointGoalEnv
from test_ppo_trainer import small_config

needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


def test_uncaptured_call_runs_the_function_every_time():
    """With capture=False every call runs the function eagerly and nothing is captured."""
    total = torch.zeros(())
    call = CapturedCall(lambda: total.add_(1.0), capture=False)
    for _ in range(6):
        call()
    assert total.item() == 6.0 and not call.captured


def test_guard_records_in_place_and_numbers_minibatches_from_each_iteration():
    """begin_iteration resets the guard's records in place (a captured graph keeps writing the same tensors) and the
    minibatch count restarts at 0: a bad gradient in the second minibatch of iteration 2 is minibatch 1."""
    guard = NanGuard([("log_std", torch.zeros(2))], num_minibatches=2, device=torch.device("cpu"))
    records = [guard.minibatch, guard.first_bad_loss, guard.loss_at_bad, guard.first_bad_grad, guard.grad_norms_at_bad]
    guard.watch_minibatch(torch.zeros(3), torch.tensor([float("nan")]))
    guard.watch_minibatch(torch.zeros(3), torch.tensor([1.0]))
    assert guard.first_bad_grad.item() == 0 and guard.minibatch.item() == 2
    guard.begin_iteration()
    assert [r is s for r, s in zip(records, [guard.minibatch, guard.first_bad_loss, guard.loss_at_bad,
                                             guard.first_bad_grad, guard.grad_norms_at_bad])] == [True] * 5
    assert guard.minibatch.item() == 0 and guard.first_bad_grad.item() == -1
    guard.watch_minibatch(torch.zeros(3), torch.tensor([1.0]))
    guard.watch_minibatch(torch.zeros(3), torch.tensor([float("inf")]))
    flags = guard.flags(torch.zeros(2, 2, 1), torch.zeros(2, 2)).tolist()
    with pytest.raises(TrainingError, match=re.escape(
            "non-finite gradient in the update of iteration 2 (epoch 0, minibatch 1) in log_std")):
        guard.check(flags, 2, torch.zeros(2, 2, 1), torch.zeros(2, 2))


def test_update_is_captured_only_where_a_graph_can_run():
    """update_graph (on by default) captures on CUDA with a feed-forward net in one process; on the CPU, with an LSTM
    or data-parallel the same update runs eagerly; a non-bool is a ConfigError."""
    assert TrainConfig(device="cuda").captures_update and TrainConfig(device="cuda:1").captures_update
    assert not TrainConfig(device="cuda", update_graph=False).captures_update
    assert not TrainConfig().captures_update  # the CPU
    assert not TrainConfig(device="cuda", net=NetConfig(lstm_size=8)).captures_update
    assert TrainConfig(device="cuda", net=NetConfig(lstm_size=8, lstm_replay="stepwise")).captures_update
    assert not TrainConfig(device="cuda", distributed=True).captures_update
    with pytest.raises(ConfigError, match=re.escape("TrainConfig.update_graph must be a bool, got 1")):
        TrainConfig(update_graph=1)


def test_resume_may_switch_the_update_graph():
    """A run saved with the update graph resumes with the eager update (and back): both train alike."""
    saved = TrainConfig(device="cuda")
    check_resume_config(saved.replace(update_graph=False), saved)
    check_resume_config(saved, saved.replace(update_graph=False))


class CountingCall(CapturedCall):
    """CapturedCall that remembers its instances, so a test can see that the trainer's graph was replayed."""

    made: list = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        CountingCall.made.append(self)


@needs_cuda
def test_captured_call_replays_with_the_inputs_written_in_place():
    """Three eager warm-up calls, the capture, then replays: each call adds the current x (written in place
    between calls) into total, as eager calls would."""
    x, total = torch.zeros(4, device="cuda"), torch.zeros(4, device="cuda")
    call = CapturedCall(lambda: total.add_(x * 2.0), capture=True)
    expected = torch.zeros(4, device="cuda")
    for step in range(8):
        x.copy_(torch.arange(4.0, device="cuda") + step)
        call()
        expected += 2.0 * x
        assert call.captured == (step >= 3)
    assert torch.equal(total, expected)


@needs_cuda
def test_captured_update_trains_exactly_as_the_eager_update(tmp_path, monkeypatch):
    """On CUDA, 5 iterations of 8 minibatches with the update as a CUDA graph end with the eager run's weights, bit
    for bit, and log the same losses and episodes: the same actions at every step."""
    monkeypatch.setattr(trainer_module, "CapturedCall", CountingCall)
    runs = {}
    for captured in (False, True):
        CountingCall.made.clear()
        cfg = small_config(tmp_path / str(captured), iterations=5).replace(device="cuda", update_graph=captured)
        result = train(cfg, env=PointGoalEnv(16, device="cuda"))
        (call,) = [made for made in CountingCall.made if made.fn.__name__ == "minibatch_gradients"]
        assert call.captured == captured and call.calls == (4 if captured else 5 * 8)
        runs[captured] = (load_checkpoint(result.run_dir)["agent"], without_timing(read_metrics(result.run_dir)))
    (eager_agent, eager_rows), (graph_agent, graph_rows) = runs[False], runs[True]
    for name, tensor in eager_agent.items():
        assert torch.equal(graph_agent[name], tensor), name
    assert graph_rows == eager_rows


@needs_cuda
def test_captured_stepwise_lstm_update_trains_exactly_as_the_eager_one(tmp_path, monkeypatch):
    """On CUDA, an LSTM replayed stepwise trains 3 iterations with its update as a CUDA graph to the eager stepwise
    run's weights, bit for bit: the rollout's sequences reach the graph through its fixed inputs."""
    monkeypatch.setattr(trainer_module, "CapturedCall", CountingCall)
    runs = {}
    for captured in (False, True):
        CountingCall.made.clear()
        cfg = small_config(tmp_path / str(captured), iterations=3, lstm=8).replace(device="cuda", update_graph=captured)
        cfg = cfg.replace(net=dataclasses.replace(cfg.net, lstm_replay="stepwise"))
        result = train(cfg, env=PointGoalEnv(16, device="cuda"))
        (call,) = [made for made in CountingCall.made if made.fn.__name__ == "minibatch_gradients"]
        assert call.captured == captured
        runs[captured] = (load_checkpoint(result.run_dir)["agent"], without_timing(read_metrics(result.run_dir)))
    (eager_agent, eager_rows), (graph_agent, graph_rows) = runs[False], runs[True]
    for name, tensor in eager_agent.items():
        assert torch.equal(graph_agent[name], tensor), name
    assert graph_rows == eager_rows


@needs_cuda
def test_captured_update_names_the_minibatch_of_a_nan_loss(tmp_path, monkeypatch):
    """A loss that turns NaN on the device at the 12th minibatch (iteration 2, epoch 0, minibatch 3) is reported
    there from inside the replayed graph, before iteration 2 is checkpointed."""
    count = torch.zeros((), device="cuda")
    real_loss = trainer_module.ppo_loss

    def poisoned(*args, **kwargs):  # counts on the device, so it counts replays too
        loss, metrics = real_loss(*args, **kwargs)
        count.add_(1.0)
        factor = torch.where(count == 12.0, float("nan"), 1.0)
        metrics["v_loss"] = metrics["v_loss"] * factor
        return loss * factor, metrics

    monkeypatch.setattr(trainer_module, "ppo_loss", poisoned)
    cfg = small_config(tmp_path, iterations=3).replace(device="cuda", update_graph=True, checkpoint_every=1)
    with pytest.raises(TrainingError, match=re.escape("non-finite loss in the update of iteration 2 (epoch 0, minibatch 3)")):
        train(cfg, env=PointGoalEnv(16, device="cuda"))
    assert load_checkpoint(tmp_path / "run")["iteration"] == 1


@needs_cuda
@pytest.mark.parametrize("networks_bf16", [False, True])
def test_captured_update_trains_the_camera_preset_exactly(tmp_path, networks_bf16):
    """camera_speed-saev-ff at its own networks (3x2048 tanh, TF32, or their hidden layers under bf16 autocast) and
    frozen encoder, 16 envs for 2 iterations of 24 minibatches: the update as CUDA graphs ends with the eager update's
    weights, bit for bit."""
    from gj_warp.ppo.presets import preset

    agents = []
    for captured in (False, True):
        base = preset("camera_speed-saev-ff")
        base = base.replace(net=dataclasses.replace(base.net, networks_bf16=networks_bf16))
        cfg = base.replace(env=base.env.replace(num_envs=16), total_steps=2 * 16 * base.ppo.num_steps, device="cuda",
                           update_graph=captured, out=str(tmp_path / str(captured)), progress=False, best_every=0)
        agents.append(load_checkpoint(train(cfg).run_dir)["agent"])
    for name, tensor in agents[0].items():
        assert torch.equal(agents[1][name], tensor), name


@needs_cuda
def test_captured_update_beside_the_episode_recorder(tmp_path):
    """quick on CUDA with --log-episodes 2: the update is captured while the recorder's writer thread waits on its
    copies, and the log holds complete episodes of envs 0 and 1, nothing dropped."""
    from gj_warp.episodes import read_episodes
    from gj_warp.ppo.presets import preset

    base = preset("quick")
    cfg = base.replace(env=base.env.replace(num_envs=4, episode_steps=10), total_steps=6 * 4 * base.ppo.num_steps,
                       device="cuda", log_episodes=2, log_every=4, out=str(tmp_path / "run"), progress=False,
                       best_every=0)
    assert cfg.captures_update
    counts = train(cfg).last_metrics["episode_log"]
    assert counts["dropped"] == 0 and counts["produced"] == counts["written"] > 0
    complete = [e for e in read_episodes(tmp_path / "run" / "episodes.mcap") if e.summary.finished and e.first_step == 0]
    assert {e.env_id for e in complete} == {0, 1}


@pytest.mark.skipif(torch.cuda.device_count() < 2, reason="needs two CUDA devices")
def test_captured_update_on_a_device_that_is_not_the_current_one(tmp_path):
    """Training on cuda:1 while cuda:0 is current warms up and captures on cuda:1's streams and ends with the eager
    update's weights there."""
    agents = []
    for captured in (False, True):
        cfg = small_config(tmp_path / str(captured), iterations=3).replace(device="cuda:1", update_graph=captured)
        agents.append(load_checkpoint(train(cfg, env=PointGoalEnv(16, device="cuda:1")).run_dir)["agent"])
    for name, tensor in agents[0].items():
        assert torch.equal(agents[1][name], tensor), name


def test_uncaptured_call_passes_its_arguments():
    """Arguments reach the function on every eager call (the rollout step's host step number)."""
    seen = []
    call = CapturedCall(seen.append, capture=False)
    for step in range(3):
        call(step)
    assert seen == [0, 1, 2]
