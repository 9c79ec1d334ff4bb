"""Encoders too large to ship (the thesis' ConvAE) are trained once on first use, kept in the cache, loaded after."""

import pytest

from gj_warp.sae import ConvAE, first_use, load_pretrained

TINY_RECIPE = dict(model="convae", image_size=24, steps=3, batch_size=4, num_envs=4, heldout_triplets=8, eval_every=2,
                   patience=5, episode_steps=40)


@pytest.fixture
def tiny_first_use(monkeypatch, tmp_path):
    """convae-small's recipe shrunk to 3 steps on 24×24 frames, the cache in a temporary folder."""
    monkeypatch.setenv("GJ_WARP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setitem(first_use.FIRST_USE, "convae-small", TINY_RECIPE)
    return tmp_path / "cache" / "checkpoints" / "convae-small.pt"


def test_convae_small_trains_on_first_use_then_loads_from_the_cache(tiny_first_use, monkeypatch, capsys):
    """The first load trains and keeps convae-small (saying where); the second loads it without training."""
    model = load_pretrained("convae-small")
    assert isinstance(model, ConvAE) and model.image_size == 24 and tiny_first_use.is_file()
    assert f"it is kept in {tiny_first_use}" in capsys.readouterr().err

    def no_training(*args, **kwargs):
        raise AssertionError("trained again")

    monkeypatch.setattr("gj_warp.sae.run.run_training", no_training)
    again = load_pretrained("convae-small")
    assert all((a == b).all() for a, b in zip(model.state_dict().values(), again.state_dict().values()))


def test_the_convae_preset_encoder_resolves_on_a_fresh_cache(tiny_first_use):
    """A camera env with NetConfig.encoder = 'convae-small' (the ConvAE presets' encoder) gets 512 features."""
    from gj_warp.config import EnvConfig
    from gj_warp.env import GroupJoinEnv
    from gj_warp.ppo.config import NetConfig
    from gj_warp.ppo.observations import make_observation_transform

    env = GroupJoinEnv(EnvConfig(num_envs=2, obs_mode="camera", camera_width=24, camera_height=24), device="cpu")
    transform = make_observation_transform(env, NetConfig(encoder="convae-small"))
    obs, _ = env.reset(seed=0)
    assert transform(obs).shape == (2, 512) and tiny_first_use.is_file()


def test_the_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    """GJ_WARP_CACHE wins, then XDG_CACHE_HOME/gj_warp, then ~/.cache/gj_warp."""
    monkeypatch.setenv("GJ_WARP_CACHE", str(tmp_path / "a"))
    assert first_use.cache_dir() == tmp_path / "a"
    monkeypatch.delenv("GJ_WARP_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert first_use.cache_dir() == tmp_path / "x" / "gj_warp"
