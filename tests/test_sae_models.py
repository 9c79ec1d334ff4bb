"""SAEV, ConvAE and Finn: shapes, ranges, the soft-argmax and presence against NumPy, the losses by hand."""

import re

import numpy as np
import pytest
import torch

from gj_warp.errors import ConfigError
from gj_warp.sae import SAEV, ConvAE, Finn, build_model
from gj_warp.sae.losses import code_loss, saev_loss, second_difference_penalty
from gj_warp.sae.spatial import distance_maps, points_to_pixels, spatial_keypoints


def numpy_keypoints(maps: np.ndarray, temperature: float) -> np.ndarray:
    """Slow reference of SPEC §7: per channel a softmax, expected row/col, ρ = Σ S·G / Σ G."""
    batch, channels, height, width = maps.shape
    rows = np.linspace(-1.0, 1.0, height)
    cols = np.linspace(-1.0, 1.0, width)
    out = np.zeros((batch, channels, 3))
    for b in range(batch):
        for c in range(channels):
            logits = maps[b, c].astype(np.float64) / temperature
            s = np.exp(logits - logits.max())
            s /= s.sum()
            x = (s * rows[:, None]).sum()
            y = (s * cols[None, :]).sum()
            d = np.sqrt((rows[:, None] - x) ** 2 + (cols[None, :] - y) ** 2)
            g = np.exp(-((8.0 * d) ** 2))
            out[b, c] = (x, y, (s * g).sum() / g.sum())
    return out


def test_soft_argmax_and_presence_match_numpy_on_random_maps():
    """x, y and ρ equal the NumPy reference on random maps, sharp and flat, non-square."""
    rng = np.random.default_rng(0)
    maps = rng.normal(size=(2, 5, 11, 13)) * np.array([0.1, 1.0, 3.0, 10.0, 30.0])[None, :, None, None]
    for temperature in (1.0, 0.37):
        got = spatial_keypoints(torch.tensor(maps, dtype=torch.float32), torch.tensor(temperature)).numpy()
        np.testing.assert_allclose(got, numpy_keypoints(maps, temperature), rtol=1e-4, atol=1e-6)


def test_presence_of_a_one_hot_map_is_one_over_the_window_mass():
    """A softmax with all mass on one pixel sits on that pixel, and ρ = G(0) / Σ G = 1 / Σ G."""
    maps = torch.full((1, 1, 9, 9), -1e4)
    maps[0, 0, 2, 6] = 0.0
    (x, y, rho), = spatial_keypoints(maps, 1.0)[0]
    grid = np.linspace(-1, 1, 9)
    assert x.item() == pytest.approx(grid[2]) and y.item() == pytest.approx(grid[6])
    d2 = (grid[:, None] - grid[2]) ** 2 + (grid[None, :] - grid[6]) ** 2
    assert rho.item() == pytest.approx(1.0 / np.exp(-64.0 * d2).sum(), rel=1e-5)


def test_distance_maps_match_the_formula():
    """Decoder input ELU(ρ − |(u, v) − (x, y)|) on the [-1, 1] grid, checked at hand-picked pixels."""
    features = torch.tensor([[0.5, -0.25, 0.3, -1.0, 1.0, 0.0]])
    maps = distance_maps(features, 5, 9)
    u, v = np.linspace(-1, 1, 5), np.linspace(-1, 1, 9)
    d = np.hypot(u[3] - 0.5, v[2] + 0.25)
    assert maps[0, 0, 3, 2].item() == pytest.approx(0.3 - d if 0.3 - d > 0 else np.expm1(0.3 - d), abs=1e-6)
    assert maps[0, 1, 0, 8].item() == pytest.approx(0.0, abs=1e-5)  # point 1 sits on the corner, ρ = 0


def test_points_to_pixels_maps_the_grid_ends_to_pixel_centres():
    """x = -1 is the centre of row 0, y = +1 the centre of the last column; output is (column, row)."""
    pixels = points_to_pixels(torch.tensor([[-1.0, 1.0], [0.0, 0.0]]), 96, 64)
    np.testing.assert_allclose(pixels.numpy(), [[63.5, 0.5], [32.0, 48.0]])


@pytest.mark.parametrize("model", [SAEV(), Finn(), ConvAE(image_size=24)])
def test_shapes_and_ranges(model):
    """encode -> (B, F), decode -> (B, 3, H, W); SAEV/Finn points in [-1, 1] and ρ in [0, 1]."""
    torch.manual_seed(0)
    size = model.image_size
    images = torch.rand(4, 3, size, size)
    features = model.eval().encode(images)
    assert features.shape == (4, model.feature_dim) and features.dtype == torch.float32
    assert model.decode(features).shape == (4, 3, size, size)
    if not isinstance(model, ConvAE):
        assert model.feature_dim == 48
        keypoints = features.view(4, 16, 3)
        assert keypoints[..., :2].abs().max() <= 1.0 and keypoints[..., 2].min() >= 0.0 and keypoints[..., 2].max() <= 1.0
    else:
        assert model.feature_dim == 512


def test_convae_default_size_has_the_original_dense_layers():
    """ConvAE at 96×96 flattens 82·82·16 into 512 and expands 512 into 96·96·16 (the original code)."""
    with torch.device("meta"):
        model = ConvAE()
    assert tuple(model.enc_dense.weight.shape) == (512, 82 * 82 * 16)
    assert tuple(model.dec_dense.weight.shape) == (96 * 96 * 16, 512)


def test_saev_is_small():
    """SAEV has ~125k parameters (the ~0.5 MB of the thesis' model)."""
    assert 120_000 < sum(p.numel() for p in SAEV().parameters()) < 130_000


def test_second_difference_penalty_by_hand():
    """Points moving at constant velocity cost 0; a kick of (3, 4) in the middle frame costs |-2·(3,4)|² = 100."""
    p0 = torch.tensor([[[0.0, 0.0]]])
    p1 = torch.tensor([[[1.0, 1.0]]])
    p2 = torch.tensor([[[2.0, 2.0]]])
    assert second_difference_penalty(p0, p1, p2).item() == 0.0
    assert second_difference_penalty(p0, p1 + torch.tensor([3.0, 4.0]), p2).item() == pytest.approx(100.0)


def test_saev_loss_terms_by_hand():
    """MSE 0.25 + 0.001·smooth 8 + 0.1·mean(ρ − 1)² with ρ = (0.5, 1): 0.25 + 0.008 + 0.0125."""
    reconstruction, target = torch.full((1, 3, 2, 2), 0.5), torch.zeros(1, 3, 2, 2)
    points = torch.zeros(3, 1, 2, 2)
    points[1, 0, 0] = torch.tensor([1.0, 1.0])  # second difference (-2, -2): |.|² = 8
    presence = torch.tensor([[0.5, 1.0]])
    loss, metrics = saev_loss(reconstruction, target, points, presence)
    assert loss.item() == pytest.approx(0.25 + 0.008 + 0.0125)
    assert metrics["mse"].item() == pytest.approx(0.25) and metrics["smooth"].item() == pytest.approx(8.0)
    assert metrics["presence_penalty"].item() == pytest.approx(0.125)


def test_code_loss_terms_by_hand():
    """MSE 0.01 + 0.001·smooth with a code kicked by 1 in one unit: second difference -2, smooth 4."""
    codes = torch.zeros(3, 2, 5)
    codes[1, 0, 3] = 1.0
    loss, metrics = code_loss(torch.full((2, 3, 4, 4), 0.1), torch.zeros(2, 3, 4, 4), codes)
    assert metrics["smooth"].item() == pytest.approx(2.0)  # (4 + 0) / 2 samples
    assert loss.item() == pytest.approx(0.01 + 0.002)


def test_wrong_image_shape_is_a_clear_error():
    """A model given NHWC images says what shape it expects."""
    with pytest.raises(ConfigError, match=re.escape("SAEV expects images of shape (B, 3, 96, 96), float in [0, 1]; got (2, 96, 96, 3)")):
        SAEV().encode(torch.rand(2, 96, 96, 3))
    with pytest.raises(ConfigError, match=re.escape("SAEV.loss expects a triplet of shape (3, B, 3, H, W); got (2, 3, 96, 96)")):
        SAEV().loss(torch.rand(2, 3, 96, 96))


def test_bad_model_config_is_rejected():
    """Unknown model names and out-of-range sizes name the field and the allowed values."""
    with pytest.raises(ConfigError, match=re.escape("model = 'vae' is not allowed; choose one of 'saev', 'convae', 'finn'")):
        build_model("vae")
    with pytest.raises(ConfigError, match=re.escape("SAEV.image_size = 8 is out of range; allowed: integers in [17, 1024]")):
        SAEV(image_size=8)


@pytest.fixture
def one_cpu_thread():
    """One intra-op thread: on a busy 2-core machine two OpenMP threads spin and run ~5x slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_tiny_saev_overfits_eight_frames(one_cpu_thread):
    """A 24×24 SAEV fitted to 8 blob triplets: reconstruction MSE falls ≥ 10× and halves the mean image's."""
    from gj_warp.sae.data import SyntheticBlobs

    torch.manual_seed(0)
    triplet = SyntheticBlobs(8, image_size=24, seed=0).sample().network_images()
    model = SAEV(image_size=24, dropout=0.0)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    mse = []
    for _ in range(500):
        loss, metrics = model.loss(triplet)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        mse.append(metrics["mse"].item())
    mean_image_mse = (triplet[1] - triplet[1].mean(0)).pow(2).mean().item()  # the best the output bias alone can do
    # Adam at 3e-3 oscillates: the best of the last 50 steps is the fitted model. On an AVX2 EPYC (seeds 0-2) it was
    # 0.17-0.27 of the mean image's MSE at step 500, while at step 300 it ranged 0.36-0.89 across the three.
    fitted = min(mse[-50:])
    assert fitted < mse[0] / 10
    assert fitted < 0.5 * mean_image_mse  # the points carry where the blobs are


def test_fresh_saev_decodes_to_its_output_bias():
    """The decoder's last convolution starts at zero, so a fresh SAEV outputs exactly its bias."""
    model = SAEV(image_size=24)
    with torch.no_grad():
        model.output_bias.uniform_()
        out = model.decode(torch.rand(2, 48))
    torch.testing.assert_close(out, model.output_bias.expand(2, 3, 24, 24))
