"""GAE, the clipped PPO loss and the observation normaliser against Python loops and hand-worked numbers."""

import math

import numpy as np
import pytest
import torch

from gj_warp.ppo.gae import compute_gae
from gj_warp.ppo.loss import ppo_loss
from gj_warp.ppo.normalizer import RunningNormalizer


def gae_loop(rewards, values, terminated, truncated, final_values, next_value, gamma, lam):
    """Per-env, per-step GAE written the slow obvious way: an episode boundary cuts the recursion; a
    truncated step's target bootstraps from V(final_obs), a terminated one's from 0."""
    steps, envs = rewards.shape
    adv = np.zeros((steps, envs))
    for n in range(envs):
        running = 0.0
        for t in reversed(range(steps)):
            if terminated[t, n]:
                target, running = rewards[t, n], 0.0
            elif truncated[t, n]:
                target, running = rewards[t, n] + gamma * final_values[t, n], 0.0
            else:
                following = next_value[n] if t == steps - 1 else values[t + 1, n]
                target = rewards[t, n] + gamma * following
            running = target - values[t, n] + gamma * lam * running
            adv[t, n] = running
    return adv


def test_gae_matches_python_loop_on_random_rollouts():
    """compute_gae equals a per-env Python loop on random rollouts with terminations and truncations."""
    rng = np.random.default_rng(0)
    steps, envs = 17, 5
    rewards, values = rng.normal(size=(steps, envs)), rng.normal(size=(steps, envs))
    ends = rng.random((steps, envs))
    terminated, truncated = ends < 0.15, (ends >= 0.15) & (ends < 0.3)
    final_values = rng.normal(size=(steps, envs))
    next_value = rng.normal(size=envs)
    as_t = lambda a: torch.tensor(a, dtype=torch.float64)
    adv, ret = compute_gae(as_t(rewards), as_t(values), as_t(terminated | truncated),
                           as_t(np.where(truncated, final_values, 0.0)), as_t(next_value), 0.97, 0.9)
    expected = gae_loop(rewards, values, terminated, truncated, final_values, next_value, 0.97, 0.9)
    assert terminated.any() and truncated.any()
    np.testing.assert_allclose(adv.numpy(), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ret.numpy(), expected + values, rtol=1e-12, atol=1e-12)


def test_gae_hand_worked_terminated_versus_truncated():
    """Three steps, an episode ending at t = 1: terminated bootstraps from 0, truncated from V(final_obs) = 6."""
    # γ = λ = 0.5, rewards (1, 2, 3), values (0.5, 1, 2), next_value 4.
    # t = 2: δ = 3 + 0.5·4 − 2 = 3                        → A2 = 3
    # t = 1 terminated: δ = 2 − 1 = 1                      → A1 = 1
    #        truncated:  δ = 2 + 0.5·6 − 1 = 4             → A1 = 4
    # t = 0: δ = 1 + 0.5·1 − 0.5 = 1, A0 = 1 + 0.25·A1     → 1.25 (terminated), 2.0 (truncated)
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [2.0]])
    dones = torch.tensor([[0.0], [1.0], [0.0]])
    next_value = torch.tensor([4.0])
    adv, ret = compute_gae(rewards, values, dones, torch.zeros(3, 1), next_value, 0.5, 0.5)
    assert adv[:, 0].tolist() == [1.25, 1.0, 3.0]
    assert ret[:, 0].tolist() == [1.75, 2.0, 5.0]
    adv, _ = compute_gae(rewards, values, dones, torch.tensor([[0.0], [6.0], [0.0]]), next_value, 0.5, 0.5)
    assert adv[:, 0].tolist() == [2.0, 4.0, 3.0]


def test_clipped_loss_hand_worked():
    """The clipped surrogate, clipped value loss, entropy bonus, KL and clip fraction on two samples."""
    # ε = 0.2. Sample 1: ratio 1.5, A = +1: max(−1.5, −1.2) = −1.2 (clipped at 1.2).
    #          Sample 2: ratio 0.5, A = −2: max(1.0, 1.6) = 1.6 (clipped at 0.8).   pg_loss = (−1.2 + 1.6)/2 = 0.2
    # Values: old (1, 0), new (1.5, −0.1), returns (2, 0); clipped new = (1.2, −0.1).
    #   unclipped squares (0.25, 0.01), clipped (0.64, 0.01) → max (0.64, 0.01) → v_loss = 0.5·0.325 = 0.1625
    #   without clipping: v_loss = 0.5·(0.25 + 0.01)/2 = 0.065
    # entropy 1.0, β = 0.01, vf 0.5: loss = 0.2 − 0.01 + 0.5·0.1625 = 0.27125
    # approx_kl = mean((r − 1) − ln r) = mean(0.5 − ln 1.5, −0.5 + ln 2) = (0.0945349 + 0.1931472)/2 = 0.1438410
    # clipfrac: |r − 1| = 0.5 > 0.2 for both → 1.0
    new_logprob = torch.tensor([math.log(1.5), math.log(0.5)], dtype=torch.float64)
    args = dict(new_logprob=new_logprob, old_logprob=torch.zeros(2, dtype=torch.float64),
                advantages=torch.tensor([1.0, -2.0], dtype=torch.float64),
                new_value=torch.tensor([1.5, -0.1], dtype=torch.float64),
                old_value=torch.tensor([1.0, 0.0], dtype=torch.float64),
                returns=torch.tensor([2.0, 0.0], dtype=torch.float64),
                entropy=torch.tensor(1.0, dtype=torch.float64), clip_coef=0.2, ent_coef=0.01, vf_coef=0.5,
                norm_adv=False)
    loss, m = ppo_loss(**args, clip_vloss=True)
    assert loss.item() == pytest.approx(0.27125, abs=1e-12)
    assert m["pg_loss"].item() == pytest.approx(0.2, abs=1e-12)
    assert m["v_loss"].item() == pytest.approx(0.1625, abs=1e-12)
    assert m["approx_kl"].item() == pytest.approx(0.1438410, abs=1e-7)
    assert m["clipfrac"].item() == 1.0
    loss, m = ppo_loss(**args, clip_vloss=False)
    assert m["v_loss"].item() == pytest.approx(0.065, abs=1e-12)
    assert loss.item() == pytest.approx(0.2 - 0.01 + 0.5 * 0.065, abs=1e-12)


def test_loss_gradient_vanishes_where_clipped():
    """A sample whose ratio is past the clip in the advantage's direction contributes no policy gradient."""
    new_logprob = torch.tensor([math.log(1.5), math.log(1.1)], requires_grad=True)
    loss, _ = ppo_loss(new_logprob, torch.zeros(2), torch.tensor([1.0, 1.0]), torch.zeros(2), torch.zeros(2),
                       torch.zeros(2), torch.tensor(0.0), 0.2, 0.0, 0.5, norm_adv=False)
    loss.backward()
    # d/dlogp of −A·r/2 = −r/2 for the unclipped sample (r = 1.1), 0 for the clipped one
    assert new_logprob.grad.tolist() == pytest.approx([0.0, -0.55])


def test_normalizer_matches_numpy_over_batches_and_clips():
    """Mean/var over several merged batches equal NumPy's over their concatenation; outputs clip at ±5."""
    rng = np.random.default_rng(1)
    batches = [rng.normal(3.0, 2.0, size=(n, 3)) for n in (5, 50, 7)]
    norm = RunningNormalizer(3, "cpu", clip=5.0)
    x0 = torch.tensor(batches[0], dtype=torch.float32)
    assert torch.equal(norm(x0), x0.clamp(-5, 5))  # before any update: identity (mean 0, var 1)
    for b in batches:
        norm.update(torch.tensor(b, dtype=torch.float32))
    allx = np.concatenate(batches)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-6)
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-5)
    assert norm.count.item() == 62
    probe = torch.tensor([[3.0, 3.0, 3.0], [1e6, -1e6, 3.0 + 2.0]])
    out = norm(probe)
    expected = (probe.double() - torch.tensor(allx.mean(0))) / torch.sqrt(torch.tensor(allx.var(0)) + 1e-8)
    assert torch.allclose(out[0], expected[0].float(), atol=1e-5)
    assert out[1, :2].tolist() == [5.0, -5.0]
    restored = RunningNormalizer(3, "cpu")
    restored.load_state_dict(norm.state_dict())
    assert torch.equal(restored(probe), out)


def test_lstm_sequence_replay_equals_stepping_with_resets():
    """Stream.sequence over stored inputs equals step-by-step acting that zeroes the state at episode starts."""
    from gj_warp.ppo.config import NetConfig
    from gj_warp.ppo.networks import Stream

    torch.manual_seed(0)
    stream = Stream(5, 0, 2, 1.0, NetConfig(hidden=(8,), lstm_size=4))
    length, batch = 6, 3
    x = torch.randn(length, batch, 5)
    starts = torch.zeros(length, batch)
    starts[2, 0] = starts[4, 1] = starts[0, 2] = 1.0
    h0 = (torch.randn(batch, 4), torch.randn(batch, 4))
    replay = stream.sequence(x, starts, h0)
    hidden, stepped = h0, []
    for t in range(length):
        keep = (1.0 - starts[t])[:, None]
        out, hidden = stream.step(x[t], (hidden[0] * keep, hidden[1] * keep))
        stepped.append(out)
    assert torch.allclose(replay, torch.stack(stepped), atol=1e-6)
    # the reset matters: without it env 0 differs after step 2
    no_reset = stream.sequence(x, torch.zeros(length, batch), h0)
    assert not torch.allclose(no_reset[2:, 0], replay[2:, 0])


def test_lstm_replay_matches_stepping_in_value_and_gradient(device):
    """replay_lstm (one fused call over sequences cut at episode starts) gives the step loop's states and the
    same gradients for the cell's weights, the inputs and the initial state, with several starts per column,
    starts at the first and the last step, and a column that never resets."""
    from gj_warp.ppo.networks import replay_lstm

    torch.manual_seed(1)
    cell = torch.nn.LSTMCell(5, 4).to(device)
    length, batch = 7, 4
    starts = torch.zeros(length, batch, device=device)
    starts[0, 0] = starts[3, 0] = starts[4, 0] = 1.0  # three pieces, one of them a single step
    starts[6, 1] = 1.0  # a start at the last step
    starts[2, 2] = starts[5, 2] = 1.0  # column 3 never resets
    inputs = [torch.randn(length, batch, 5), torch.randn(batch, 4), torch.randn(batch, 4)]

    def run(replay: bool):
        x, h0, c0 = (t.to(device).requires_grad_(True) for t in inputs)
        cell.zero_grad()
        if replay:
            h = replay_lstm(cell, x, starts, (h0, c0))
        else:
            hidden, steps = (h0, c0), []
            for t in range(length):
                keep = (1.0 - starts[t])[:, None]
                hidden = cell(x[t], (hidden[0] * keep, hidden[1] * keep))
                steps.append(hidden[0])
            h = torch.stack(steps)
        (h * torch.linspace(-1, 2, 4, device=device)).sum().backward()
        return h.detach(), [x.grad, h0.grad, c0.grad] + [p.grad.clone() for p in cell.parameters()]

    # float32 on CUDA too: cuDNN's fused LSTM and the cell's matmuls may round through TF32 (cuDNN's default, and the
    # trainer's TrainConfig.tf32 for matmuls, process-wide), whose 10-bit mantissa puts ~1e-4 between the two paths
    # (1.9e-4 measured on an H100, issue 57). This test is about the recurrence, not about TF32's rounding.
    saved = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = False
    try:
        (h_replay, grads_replay), (h_step, grads_step) = run(True), run(False)
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = saved
    torch.testing.assert_close(h_replay, h_step, rtol=1e-5, atol=1e-6)
    for a, b in zip(grads_replay, grads_step):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    assert grads_step[1][0].abs().sum() == 0  # column 0 opens an episode at t = 0: its h0 is never used
    assert grads_step[1][1].abs().sum() > 0


def test_stepwise_lstm_replay_is_the_step_loop_and_matches_the_fused_replay():
    """step_lstm (NetConfig.lstm_replay = 'stepwise', static shapes for a CUDA graph) gives the fused replay's states
    and gradients over sequences with episode starts, and a Stream replays with the one its config names."""
    from gj_warp.ppo.config import NetConfig
    from gj_warp.ppo.networks import Stream, replay_lstm, step_lstm

    torch.manual_seed(2)
    cell = torch.nn.LSTMCell(3, 4)
    starts = torch.zeros(6, 3)
    starts[0, 0] = starts[2, 1] = starts[5, 2] = 1.0
    x, h0, c0 = torch.randn(6, 3, 3), torch.randn(3, 4), torch.randn(3, 4)

    def grads(replay):
        cell.zero_grad()
        xs = x.clone().requires_grad_(True)
        out = replay(cell, xs, starts, (h0, c0))
        (out * torch.linspace(-1, 2, 4)).sum().backward()
        return out.detach(), [xs.grad] + [p.grad.clone() for p in cell.parameters()]

    (fused, fused_grads), (stepwise, stepwise_grads) = grads(replay_lstm), grads(step_lstm)
    torch.testing.assert_close(stepwise, fused, rtol=1e-5, atol=1e-6)
    for a, b in zip(stepwise_grads, fused_grads):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    net = NetConfig(hidden=(4,), lstm_size=4, lstm_replay="stepwise")
    assert Stream(3, 0, 2, 0.01, net).replay is step_lstm and Stream(3, 0, 2, 0.01, NetConfig(lstm_size=4)).replay is replay_lstm


def test_storage_sequences_layout():
    """sequences() cuts [T, N] into seq_len chunks: column s·N + n is env n's steps s·L … s·L + L − 1."""
    from gj_warp.ppo.storage import RolloutStorage

    storage = RolloutStorage(8, 3, 2, 2, torch.device("cpu"), lstm_size=4, seq_len=4)
    storage.values.copy_(torch.arange(24, dtype=torch.float32).reshape(8, 3))
    storage.initial_hidden.copy_(torch.arange(2 * 4 * 3 * 4, dtype=torch.float32).reshape(2, 4, 3, 4))
    seq = storage.sequences()
    assert seq["values"].shape == (4, 6)
    for s in range(2):
        for n in range(3):
            assert seq["values"][:, s * 3 + n].tolist() == storage.values[s * 4:(s + 1) * 4, n].tolist()
            assert torch.equal(seq["initial_hidden"][:, s * 3 + n], storage.initial_hidden[s, :, n])


def test_schedule_decays_linearly_from_the_first_iteration():
    """PPOConfig.schedule, hand-worked: iteration 3 of 4 has half the decay left (lr 1.5e-4, ε 0.15, β 5.05e-4)."""
    from gj_warp.ppo.config import PPOConfig

    ppo = PPOConfig(learning_rate=3e-4, clip_coef=0.2, clip_coef_final=0.1, ent_coef=1e-3, ent_coef_final=1e-5)
    assert ppo.schedule(1, 4) == (3e-4, 0.2, 1e-3)
    assert ppo.schedule(3, 4) == pytest.approx((1.5e-4, 0.15, 5.05e-4), rel=1e-12)
    assert ppo.schedule(4, 4) == pytest.approx((0.75e-4, 0.125, 2.575e-4), rel=1e-12)
    assert PPOConfig(anneal=False, learning_rate=1e-4).schedule(3, 4) == (1e-4, 0.2, 1e-3)


def test_finished_episode_statistics_hand_worked():
    """Two steps of three envs: env 1 ends at step 0 and env 2 at step 1; the totals count exactly those episodes,
    their return, success and length as the env reports them and their reward terms summed over their own steps,
    and an ended env's running terms restart."""
    from gj_warp.ppo.episode_stats import add_finished_episodes
    from gj_warp.ppo.storage import RolloutCarry

    carry = RolloutCarry(raw=torch.zeros(3, 1), episode_start=torch.zeros(3), policy_hidden=None, value_hidden=None)

    def info(returns, success, length, join, rude):
        return {"episode_return": torch.tensor(returns), "episode_success": torch.tensor(success),
                "episode_length": torch.tensor(length),
                "reward_terms": {"join": torch.tensor(join), "rude": torch.tensor(rude)}}

    first = info([0.5, 2.0, 0.0], [False, True, False], [3, 7, 1], [0.1, 1.0, 0.2], [-0.5, 0.0, 0.0])
    totals = add_finished_episodes(None, carry, torch.tensor([0.0, 1.0, 0.0]), first)
    assert carry.term_names == ("join", "rude")
    assert totals.tolist() == pytest.approx([1, 2.0, 1, 7, 1.0, 0.0])
    assert torch.allclose(carry.episode_terms, torch.tensor([[0.1, -0.5], [0.0, 0.0], [0.2, 0.0]]))  # env 1 restarted
    second = info([0.7, 0.3, -1.5], [False, False, False], [4, 1, 2], [0.1, 0.3, 0.4], [0.0, 0.0, -2.0])
    totals = add_finished_episodes(totals, carry, torch.tensor([0.0, 0.0, 1.0]), second)
    # env 2's episode: terms 0.2 + 0.4 = 0.6 of join and 0 - 2 = -2 of rude, return -1.5 as reported, length 2
    assert totals.tolist() == pytest.approx([2, 0.5, 1, 9, 1.6, -2.0])
    assert torch.allclose(carry.episode_terms, torch.tensor([[0.2, -0.5], [0.3, 0.0], [0.0, 0.0]]))
