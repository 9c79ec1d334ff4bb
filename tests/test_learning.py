"""Learning regression on the default task, sized for CI: PPO must learn a polite join of a small problem."""

import pytest

from gj_warp import EnvConfig
from gj_warp.evaluation import evaluate_policy
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.policy import policy_source
from gj_warp.ppo.trainer import train


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """A run of quick's shape on near starts (2.5-4 m from C, the group at the origin, 10 s episodes)."""
    out = tmp_path_factory.mktemp("learning") / "run"
    env = EnvConfig(num_envs=64, center_range=0.0, robot_range=4.0, episode_steps=600)
    cfg = TrainConfig(env=env, ppo=PPOConfig(num_steps=32, num_minibatches=4, update_epochs=4, learning_rate=1e-3),
                      net=NetConfig(hidden=(64, 64)), total_steps=LEARNING_STEPS, seed=0, out=str(out),
                      best_every=0, progress=False)
    result = train(cfg)
    assert result.finished
    return {name: evaluate_policy(policy, env, 256, "cpu", 12345)
            for name, policy in (("learned", policy_source(str(out))), ("straight", "straight"), ("sfm", "sfm"))}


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
