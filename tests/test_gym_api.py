"""The gymnasium faces: make() gives a checked numpy single env, make_vec() the batched env as a VectorEnv."""

import copy
import pickle
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import gj_warp  # noqa: F401  (registers the env id)
from gj_warp import ActionError, ConfigError, EnvConfig, GroupJoinEnv
from gj_warp.gym_api import GroupJoinVectorEnv
from gj_warp.gym_single import GroupJoinSingleEnv

ID = "gj_warp/GroupJoin-v0"
ZERO = np.zeros(2, np.float32)


# ---- the single env ---------------------------------------------------------------------------------
@pytest.mark.parametrize("obs_mode", ["vector", "camera", "camera_speed"])
def test_single_env_passes_check_env_without_warnings(obs_mode):
    """gymnasium.make gives a numpy env that passes gymnasium's env checker without a warning (bounded spaces)."""
    env = gym.make(ID, obs_mode=obs_mode, camera_width=16, camera_height=16)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert info == {}
    obs, reward, terminated, truncated, info = env.step(ZERO)
    assert isinstance(reward, float) and set(info) >= {"step_cost", "success"} and info["is_success"] is False


def test_single_env_ends_at_the_terminal_state_and_says_whether_it_succeeded():
    """The last step returns the ended episode's observation, leaves the env (and render) at that state, and
    reports is_success; the core env in SAME_STEP mode agrees on the final observation and state."""
    env = gym.make(ID, episode_steps=3, render_mode="rgb_array_topdown")
    native = GroupJoinEnv(EnvConfig(num_envs=1, episode_steps=3))
    env.reset(seed=1)
    native.reset(seed=1)
    for _ in range(3):
        obs, _, terminated, truncated, info = env.step(ZERO)
        _, _, _, _, native_info = native.step(torch.zeros(1, 2))
    assert truncated and not terminated and info["is_success"] is False
    np.testing.assert_array_equal(obs, native_info["final_obs"][0].numpy())
    core = env.unwrapped.env
    np.testing.assert_array_equal(core.state.robot_pos.numpy(), native_info["final_state"]["robot_pos"].numpy())
    last_frame = env.render()
    env.reset()
    assert last_frame.shape == (256, 256, 3) and not np.array_equal(env.render(), last_frame)


def test_single_env_reset_plays_every_episode_of_the_stream():
    """reset() after an ended episode starts the next episode index, the one the core env auto-resets to."""
    env = gym.make(ID, episode_steps=2)
    native = GroupJoinEnv(EnvConfig(num_envs=1, episode_steps=2))
    first, _ = env.reset(seed=4)
    native.reset(seed=4)
    np.testing.assert_array_equal(first, native._obs[0].numpy())
    for _ in range(2):
        env.step(ZERO)
        native_obs, *_ = native.step(torch.zeros(1, 2))
    second, _ = env.reset()
    np.testing.assert_array_equal(second, native_obs[0].numpy())
    assert int(env.unwrapped.env.state.episode[0]) == 1
    again, _ = env.reset()  # a reset of an unplayed episode keeps it
    np.testing.assert_array_equal(again, second)


def test_the_episode_limit_is_one_number():
    """spec.max_episode_steps is the env's episode_steps; max_episode_steps=K truncates at K with is_success on
    every step; disagreeing values are refused."""
    assert gym.make(ID).spec.max_episode_steps == EnvConfig().episode_steps
    assert gym.make(ID, episode_steps=5).spec.max_episode_steps == 5
    env = gym.make(ID, max_episode_steps=7)
    assert env.spec.max_episode_steps == 7
    env.reset(seed=0)
    steps = [env.step(ZERO) for _ in range(7)]
    assert [s[3] for s in steps] == [False] * 6 + [True]
    assert [s[4]["is_success"] for s in steps] == [False] * 7  # standing still never joins
    # gymnasium.make keeps its max_episode_steps for its TimeLimit; the class itself takes both and refuses a clash.
    with pytest.raises(ConfigError, match=re.escape("gymnasium.make: max_episode_steps=7 and episode_steps=5 disagree")):
        GroupJoinSingleEnv(max_episode_steps=7, episode_steps=5)
    assert gym.make_vec(ID, num_envs=2, max_episode_steps=7).env.config.episode_steps == 7


@pytest.mark.parametrize("kwargs, message", [
    ({"num_envs": 4}, "gymnasium.make gives one env; got num_envs=4. For a batch use "
                      "gymnasium.make_vec('gj_warp/GroupJoin-v0', num_envs=4, device=...)"),
    ({"device": "cuda"}, "gymnasium.make gives one env on the CPU; got device='cuda'. For envs on 'cuda' use "
                         "gymnasium.make_vec('gj_warp/GroupJoin-v0', num_envs=N, device='cuda')"),
    ({"episode_step": 3}, "gymnasium.make() got an unexpected keyword argument 'episode_step'; allowed: the EnvConfig "
                          "fields"),
    ({"render_mode": "human"}, "gymnasium.make: render_mode='human' is not allowed; choose None or one of "
                               "'rgb_array', 'rgb_array_topdown'"),
])
def test_single_env_refuses_batch_arguments_by_name(kwargs, message):
    """Arguments that belong to make_vec, or to no env, raise ConfigError saying what to use instead."""
    with pytest.raises(ConfigError, match=re.escape(message)):
        gym.make(ID, **kwargs)


def test_single_env_copies_and_pickles_mid_episode():
    """deepcopy and pickle give envs that continue exactly as the original does."""
    env = gym.make(ID)
    env.reset(seed=2)
    for _ in range(5):
        env.step(np.array([0.5, -0.3], np.float32))
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    action = np.array([-0.2, 0.9], np.float32)
    expected = env.step(action)[0]
    for other in copies:
        np.testing.assert_array_equal(other.step(action)[0], expected)


def test_single_env_render_modes_and_fps():
    """render_fps is 1/dt; rgb_array gives the first-person frame, rgb_array_topdown the view from above."""
    env = gym.make(ID, dt=1 / 30, render_mode="rgb_array", camera_width=24, camera_height=16)
    assert env.metadata["render_fps"] == 30
    env.reset(seed=0)
    assert env.render().shape == (16, 24, 3)


# ---- the batched env --------------------------------------------------------------------------------
def test_make_vec_gives_numpy_copies_by_default():
    """make_vec returns GroupJoinVectorEnv speaking numpy, NEXT_STEP, arrays the caller may keep."""
    venv = gym.make_vec(ID, num_envs=5)
    assert isinstance(venv, GroupJoinVectorEnv) and venv.num_envs == 5
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = venv.reset(seed=0)
    kept = obs.copy()
    next_obs, reward, terminated, truncated, info = venv.step(venv.action_space.sample())
    assert isinstance(next_obs, np.ndarray) and next_obs.shape == (5, 16) and next_obs is not obs
    assert not np.shares_memory(next_obs, obs) and np.array_equal(obs, kept)
    assert reward.shape == (5,) and terminated.dtype == np.bool_ and isinstance(info["reward_terms"]["success"], np.ndarray)
    assert venv.observation_space.shape == (5, 16) and venv.action_space.shape == (5, 2)


def test_make_vec_zero_copy_torch_returns_the_core_buffers():
    """array="torch", copy=False gives the core env's own tensors; copy=True (torch) gives clones."""
    venv = gym.make_vec(ID, num_envs=3, array="torch", copy=False)
    obs, _ = venv.reset(seed=0)
    assert obs.data_ptr() == venv.env._obs.data_ptr()
    assert venv.step(torch.zeros(3, 2))[0].data_ptr() == venv.env._obs.data_ptr()
    cloned = gym.make_vec(ID, num_envs=3, array="torch")
    obs, _ = cloned.reset(seed=0)
    assert isinstance(obs, torch.Tensor) and obs.data_ptr() != cloned.env._obs.data_ptr()


@pytest.mark.parametrize("actions", [
    np.full((4, 2), 0.5, np.float32), np.full((4, 2), 0.5), torch.full((4, 2), 0.5, dtype=torch.float64),
    [[0.5, 0.5]] * 4,
])
def test_make_vec_accepts_what_the_action_space_samples(actions):
    """numpy float32/float64 arrays, float64 tensors and nested lists all step like a float32 tensor."""
    venv = gym.make_vec(ID, num_envs=4)
    reference = gym.make_vec(ID, num_envs=4)
    venv.reset(seed=3)
    reference.reset(seed=3)
    np.testing.assert_array_equal(venv.step(actions)[0], reference.step(torch.full((4, 2), 0.5))[0])


@pytest.mark.parametrize("actions, message", [
    (np.zeros((4, 3)), "actions must have shape (4, 2); got (4, 3)"),
    (np.zeros(2), "actions must have shape (4, 2); got (2,)"),
    (np.array([["a", "b"]] * 4), "actions must be an array of shape (4, 2) of real numbers (numpy or torch); got dtype <U1"),
    (torch.zeros(4, 2, dtype=torch.bool), "actions must be an array of shape (4, 2) of real numbers (numpy or torch); got dtype torch.bool"),
])
def test_make_vec_refuses_bad_actions_by_shape(actions, message):
    """Actions that are not (N, 2) real numbers raise ActionError naming the shape, and nothing is stepped."""
    venv = gym.make_vec(ID, num_envs=4)
    venv.reset(seed=0)
    with pytest.raises(ActionError, match=re.escape(message)):
        venv.step(actions)
    assert int(venv.env.state.step.sum()) == 0


CAMERA = {"obs_mode": "camera_speed", "camera_width": 16, "camera_height": 16}


def _numpy(x):
    return {k: v.clone().numpy() for k, v in x.items()} if isinstance(x, dict) else x.clone().numpy()


def assert_same(a, b):
    """Equal observations, vector or dict (camera modes)."""
    if isinstance(a, dict):
        assert set(a) == set(b)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    else:
        np.testing.assert_array_equal(a, b)


def _native_run(steps: int, **kwargs):
    """(first obs, [(obs after each step, final_obs)]) of the core env in its own SAME_STEP mode, zero actions."""
    native = GroupJoinEnv(EnvConfig(num_envs=2, **kwargs))
    first = _numpy(native.reset(seed=9)[0])
    rows = []
    for _ in range(steps):
        obs, _, _, _, info = native.step(torch.zeros(2, 2))
        rows.append((_numpy(obs), _numpy(info["final_obs"])))
    return first, rows


@pytest.mark.parametrize("obs_kwargs", [{}, CAMERA], ids=["vector", "camera_speed"])
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_every_autoreset_mode_plays_the_core_envs_episodes(mode, obs_kwargs):
    """In each mode env i's episodes are the core env's (seed, i, e) episodes, laid out as gymnasium says."""
    first, native = _native_run(steps=5, episode_steps=3, **obs_kwargs)
    venv = gym.make_vec(ID, num_envs=2, episode_steps=3, autoreset_mode=mode, **obs_kwargs)
    assert venv.metadata["autoreset_mode"] == mode
    obs, _ = venv.reset(seed=9)
    assert_same(obs, first)
    for t in range(2):
        assert_same(venv.step(np.zeros((2, 2)))[0], native[t][0])
    obs, _, terminated, truncated, info = venv.step(np.zeros((2, 2)))
    assert (truncated & ~terminated).all() and info["_episode_length"].all() and (info["episode_length"] == 3).all()
    if mode == AutoresetMode.SAME_STEP:  # the next episode's first observation, the ended one's in final_obs
        assert_same(obs, native[2][0])
        assert_same(info["final_obs"], native[2][1])
        assert info["_final_obs"].all() and info["_final_info"].all() and info["final_info"]["is_success"].dtype == np.bool_
        assert_same(venv.step(np.zeros((2, 2)))[0], native[3][0])
        return
    assert_same(obs, native[2][1])  # the terminal observation itself
    assert "final_obs" not in info
    if mode == AutoresetMode.NEXT_STEP:  # the next step resets: first observation, reward 0, not done
        obs, reward, terminated, truncated, _ = venv.step(np.ones((2, 2)))
        assert (reward == 0).all() and not (terminated | truncated).any()
    else:  # DISABLED: the caller resets
        obs, _ = venv.reset(options={"reset_mask": np.array([True, True])})
    assert_same(obs, native[2][0])
    assert_same(venv.step(np.zeros((2, 2)))[0], native[3][0])


def test_reset_gives_a_fresh_info_and_accepts_a_list_of_seeds():
    """reset() returns a new empty info each time; seed=[a, b] seeds env i as seed=a / seed=b would."""
    venv = gym.make_vec(ID, num_envs=2)
    first_info = venv.reset(seed=0)[1]
    venv.step(np.zeros((2, 2)))
    second_info = venv.reset(seed=0)[1]
    assert first_info == {} and second_info == {} and first_info is not second_info
    mixed, _ = venv.reset(seed=[5, 6])
    assert np.array_equal(mixed[0], venv.reset(seed=5)[0][0]) and np.array_equal(mixed[1], venv.reset(seed=6)[0][1])
    with pytest.raises(ConfigError, match=re.escape("reset: a list of seeds must have one entry per env (2); got 3")):
        venv.reset(seed=[1, 2, 3])


def test_make_vec_renders_per_env_numpy_frames():
    """render() gives a tuple of N RGB uint8 numpy frames (first-person or top-down); render_fps is 1/dt."""
    venv = gym.make_vec(ID, num_envs=3, render_mode="rgb_array", camera_width=16, camera_height=12, dt=0.02)
    venv.reset(seed=0)
    frames = venv.render()
    assert isinstance(frames, tuple) and len(frames) == 3 and frames[0].shape == (12, 16, 3) and frames[0].dtype == np.uint8
    assert venv.metadata["render_fps"] == 50
    top = gym.make_vec(ID, num_envs=2, render_mode="rgb_array_topdown")
    top.reset(seed=0)
    assert [f.shape for f in top.render()] == [(256, 256, 3)] * 2


def test_make_vec_episode_statistics_match_the_env():
    """episode_statistics=True writes info["episode"] {r, l, t} and _episode at each episode end."""
    venv = gym.make_vec(ID, num_envs=2, episode_steps=4, episode_statistics=True)
    venv.reset(seed=1)
    for _ in range(4):
        _, _, _, _, info = venv.step(np.zeros((2, 2)))
    assert info["_episode"].all() and (info["episode"]["l"] == 4).all() and (info["episode"]["t"] >= 0).all()
    np.testing.assert_allclose(info["episode"]["r"], info["episode_return"], rtol=1e-6)


@pytest.mark.parametrize("kwargs, message", [
    ({"autoreset_mode": "sometimes"}, "make_vec: autoreset_mode='sometimes' is not allowed; choose one of "
                                      "AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED"),
    ({"array": "jax"}, "make_vec: array='jax' is not allowed; choose one of 'numpy', 'torch'"),
    ({"copy": 1}, "make_vec: copy must be a bool; got 1"),
    ({"num_humnas": 3}, "make_vec() got an unexpected keyword argument 'num_humnas'; allowed: the EnvConfig fields"),
])
def test_make_vec_refuses_bad_options_by_name(kwargs, message):
    """Bad make_vec options raise ConfigError naming the option and what is allowed."""
    with pytest.raises(ConfigError, match=re.escape(message)):
        gym.make_vec(ID, num_envs=2, **kwargs)


def test_make_vec_pickles():
    """A pickled make_vec env continues exactly as the original."""
    venv = gym.make_vec(ID, num_envs=2)
    venv.reset(seed=0)
    venv.step(np.full((2, 2), 0.3))
    other = pickle.loads(pickle.dumps(venv))
    np.testing.assert_array_equal(other.step(np.ones((2, 2)))[0], venv.step(np.ones((2, 2)))[0])


def episode_ends(env, seed=3, steps=30):
    """(step number, the info's is_success) where a still-standing robot's episodes end within ``steps`` steps."""
    env.reset(seed=seed)
    ends = []
    for t in range(1, steps + 1):
        *_, truncated, info = env.step(ZERO)
        if truncated:
            ends.append((t, info.get("is_success")))
            env.reset()
    return ends


@pytest.mark.parametrize("make_kwargs", [{"max_episode_steps": 7}, {"episode_steps": 9}, {}])
def test_the_episode_limit_survives_the_spec_and_its_json(make_kwargs):
    """gym.make(env.spec) and gym.make(EnvSpec.from_json(spec.to_json())) end episodes where the original does."""
    from gymnasium.envs.registration import EnvSpec

    env = gym.make(ID, **make_kwargs)
    limit = make_kwargs.get("max_episode_steps", make_kwargs.get("episode_steps", EnvConfig().episode_steps))
    for rebuilt in (gym.make(env.spec), gym.make(EnvSpec.from_json(env.spec.to_json()))):
        assert rebuilt.spec.max_episode_steps == env.spec.max_episode_steps == limit
        if limit < 30:
            assert episode_ends(rebuilt) == episode_ends(env) == [(t, False) for t in range(limit, 31, limit)]


def test_the_registration_has_a_reward_threshold_and_no_stack_reading():
    """spec.reward_threshold is straight's mean return on the default task (RESULTS.md reward-polite); the single env
    is built from make's keyword arguments alone, reading no caller's frame."""
    import inspect

    from gj_warp import gym_single

    spec = gym.spec(ID)
    assert spec.reward_threshold == 0.8003 and spec.max_episode_steps is None
    assert spec.entry_point == "gj_warp.gym_single:make_single_env"
    assert "_getframe" not in inspect.getsource(gym_single)


def stepped_vector_twins(steps=30):
    """Two make_vec envs of 4, seeded and stepped alike (same actions) for ``steps`` steps."""
    twins = [gym.make_vec(ID, num_envs=4) for _ in range(2)]
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 4, 2)).astype(np.float32)
    for venv in twins:
        venv.reset(seed=11)
        for a in actions:
            venv.step(a)
    return twins


def test_a_refused_vector_reset_changes_nothing():
    """After 30 steps, reset(seed=[7, 7, 7, -1]) raises ConfigError and leaves every env as its twin's (which was not
    reset); seed=[7, 7, 7, None] resets envs 0-2 under seed 7 and env 3 unseeded."""
    venv, twin = stepped_vector_twins()
    message = "reset: a list of seeds must hold non-negative ints or None; got [7, 7, 7, -1]"
    with pytest.raises(ConfigError, match=re.escape(message)):
        venv.reset(seed=[7, 7, 7, -1])
    for name, tensor in venv.env.state.items():
        torch.testing.assert_close(tensor, twin.env.state[name], rtol=0, atol=0, msg=name)
    same = np.zeros((4, 2), np.float32)
    np.testing.assert_array_equal(venv.step(same)[0], twin.step(same)[0])
    obs, _ = venv.reset(seed=[7, 7, 7, None])
    assert venv.env.state.seed[:3].tolist() == [7, 7, 7] and venv.env.state.episode[:3].tolist() == [0, 0, 0]
    assert int(venv.env.state.seed[3]) == 11 and int(venv.env.state.episode[3]) >= 1  # its own stream, next episode
    np.testing.assert_array_equal(obs[:3], gym.make_vec(ID, num_envs=4).reset(seed=7)[0][:3])


def test_a_refused_single_reset_changes_nothing():
    """A refused seed leaves the single env and its np_random as its twin's."""
    env, twin = gym.make(ID), gym.make(ID)
    for e in (env, twin):
        e.reset(seed=5)
        for _ in range(3):
            e.step(np.array([0.5, -0.2], np.float32))
    with pytest.raises(ConfigError, match=re.escape("reset: seed must be a non-negative int; got -1")):
        env.reset(seed=-1)
    assert env.unwrapped.np_random_seed == twin.unwrapped.np_random_seed == 5
    np.testing.assert_array_equal(env.step(ZERO)[0], twin.step(ZERO)[0])


@pytest.mark.parametrize("make", [lambda: gym.make(ID, frameskip=4), lambda: gym.make_vec(ID, num_envs=2, frameskip=4)])
def test_an_unknown_keyword_is_a_type_error_in_pythons_wording(make):
    """An unknown keyword (torchrl's GymEnv probes with frameskip=) is a TypeError worded as Python words it, and
    still a ConfigError."""
    with pytest.raises(TypeError, match=re.escape("got an unexpected keyword argument 'frameskip'")) as caught:
        make()
    assert isinstance(caught.value, ConfigError) and isinstance(caught.value, gj_warp.UnknownKeywordError)
