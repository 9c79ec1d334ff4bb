"""Learning regression from pixels, sized for CI: quick-camera's policy must learn to join politely from its frames."""

import dataclasses

import pytest

from gj_warp.evaluation import evaluate_policy
from gj_warp.ppo.policy import policy_source
from gj_warp.ppo.presets import preset
from gj_warp.ppo.trainer import train

CAMERA_LEARNING_STEPS = 200_000
"""About 2.5 minutes on one core of this AVX2 EPYC, eager. Measured with the test's config, 256 episodes: seeds
0 / 1 / 2 intrude 5.7 / 3.9 / 3.6 steps (straight 12.7); 100k steps gave 18.5 / 8.5 on seeds 0 / 1; seed 0 through a
1° view, which all but blinds it, 15.7 with a return of -1.08 below sfm's -0.69: it fails without sight of them."""


@pytest.fixture(scope="module")
def learned_from_pixels(tmp_path_factory):
    """quick-camera (24×24 frames of a 53° view, saev-24 at 8x, LSTM of 64) on the vector test's near starts (2.5-4 m
    from C, the group at the origin, 10 s episodes), its encoder eager so that CI needs no compiler warm-up."""
    out = tmp_path_factory.mktemp("camera-learning") / "run"
    base = preset("quick-camera")
    env = dataclasses.replace(base.env, center_range=0.0, robot_range=4.0, episode_steps=600)
    cfg = dataclasses.replace(base, env=env, net=dataclasses.replace(base.net, encoder_compile=False),
                              total_steps=CAMERA_LEARNING_STEPS, seed=0, out=str(out), best_every=0, progress=False)
    assert train(cfg).finished
    return {name: evaluate_policy(policy, env, 256, "cpu", 12345)
            for name, policy in (("learned", policy_source(str(out))), ("straight", "straight"), ("sfm", "sfm"))}


def test_ppo_learns_to_join_politely_from_pixels(learned_from_pixels):
    """The final policy joins in at least 95 % of 256 episodes, intrudes on personal space for less than 0.6 of
    straight's steps (and so of sfm's), displaces humans less than sfm and out-earns sfm."""
    policy, straight, sfm = (learned_from_pixels[name] for name in ("learned", "straight", "sfm"))
    assert policy.success_rate >= 0.95, policy
    assert policy.intrusion_steps < 0.6 * min(straight.intrusion_steps, sfm.intrusion_steps), (policy, straight, sfm)
    assert policy.human_displacement_m < sfm.human_displacement_m, (policy, sfm)
    assert policy.mean_return > sfm.mean_return, (policy, sfm)
