"""Learning regression on the default task, sized for CI: PPO must learn a polite join of a small problem, from the
vector observation and from pixels."""

import dataclasses

import pytest

from gj_warp import EnvConfig
from gj_warp.evaluation import evaluate_policy
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.policy import policy_source
from gj_warp.ppo.presets import preset
from gj_warp.ppo.trainer import train

NEAR_STARTS = dict(center_range=0.0, robot_range=4.0, episode_steps=600)
"""The small problem: the group at the origin, the robot 2.5-4 m from C, 10 s episodes."""


def beside_baselines(out, env: EnvConfig) -> dict:
    """The run's final deterministic policy, straight and sfm on the same 256 random episodes."""
    return {name: evaluate_policy(policy, env, 256, "cpu", 12345)
            for name, policy in (("learned", policy_source(str(out))), ("straight", "straight"), ("sfm", "sfm"))}


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """A run of quick's shape on near starts."""
    out = tmp_path_factory.mktemp("learning") / "run"
    env = EnvConfig(num_envs=64, **NEAR_STARTS)
    cfg = TrainConfig(env=env, ppo=PPOConfig(num_steps=32, num_minibatches=4, update_epochs=4, learning_rate=1e-3),
                      net=NetConfig(hidden=(64, 64)), total_steps=LEARNING_STEPS, seed=0, out=str(out),
                      best_every=0, progress=False)
    result = train(cfg)
    assert result.finished
    return beside_baselines(out, env)


LEARNING_STEPS = 900_000  # ~30 s on one core; seeds 0 and 1 then intrude 4.3 and 3.6 steps (straight: 12.7)


def test_ppo_learns_to_join(learned):
    """The final deterministic policy joins in at least 95 % of 256 random episodes (untrained: about 10 %)."""
    assert learned["learned"].success_rate >= 0.95, learned["learned"]


def test_ppo_learns_to_join_politely(learned):
    """It intrudes on personal space less than half as long as straight (and so sfm), displaces humans less than
    sfm and out-earns sfm."""
    policy, straight, sfm = learned["learned"], learned["straight"], learned["sfm"]
    assert policy.intrusion_steps < 0.5 * min(straight.intrusion_steps, sfm.intrusion_steps), (policy, straight, sfm)
    assert policy.human_displacement_m < sfm.human_displacement_m, (policy, sfm)
    assert policy.mean_return > sfm.mean_return, (policy, sfm)


CAMERA_LEARNING_STEPS = 200_000
"""About 2.5-4 minutes on one core, eager. Measured with the test's config, 256 episodes (straight intrudes 12.7
steps): on an AVX2 EPYC (float32 encoder) seeds 0 / 1 / 2 intrude 5.7 / 3.9 / 3.6 steps; on an AVX512-BF16 EPYC,
where the preset's encoder runs in bf16, seeds 0 / 1 7.9 / 5.3, and seed 0 in float32 5.0: the CPU's instruction set
and the encoder's precision send one seed down other paths, so the threshold leaves room above the worst, 7.9. 100k
steps gave 18.5 / 8.5 on seeds 0 / 1 (AVX2); seed 0 through a 1° view, which all but blinds it, 15.7 with a return of
-1.08 below sfm's -0.69: it fails without sight of the humans."""


@pytest.fixture(scope="module")
def learned_from_pixels(tmp_path_factory):
    """quick-camera (24×24 frames of a 53° view, saev-24 at 8x, LSTM of 64) on near starts, its encoder eager so that
    CI needs no compiler warm-up."""
    out = tmp_path_factory.mktemp("camera-learning") / "run"
    base = preset("quick-camera")
    env = dataclasses.replace(base.env, **NEAR_STARTS)
    cfg = dataclasses.replace(base, env=env, net=dataclasses.replace(base.net, encoder_compile=False),
                              total_steps=CAMERA_LEARNING_STEPS, seed=0, out=str(out), best_every=0, progress=False)
    assert train(cfg).finished
    return beside_baselines(out, env)


def test_ppo_learns_to_join_politely_from_pixels(learned_from_pixels):
    """The final policy joins in at least 95 % of 256 episodes, intrudes on personal space for less than 0.8 of
    straight's steps (and so of sfm's), displaces humans less than sfm and out-earns sfm."""
    policy, straight, sfm = (learned_from_pixels[name] for name in ("learned", "straight", "sfm"))
    assert policy.success_rate >= 0.95, policy
    assert policy.intrusion_steps < 0.8 * min(straight.intrusion_steps, sfm.intrusion_steps), (policy, straight, sfm)
    assert policy.human_displacement_m < sfm.human_displacement_m, (policy, sfm)
    assert policy.mean_return > sfm.mean_return, (policy, sfm)
