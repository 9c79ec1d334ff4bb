"""The state-representation autoencoders of SPEC §7: SAEV, ConvAE and Finn.

All three share the thesis' encoder convolutions (stride 1, valid padding, 96 -> 90 -> 86 -> 82):

    conv 64@7×7 → ELU → BN → dropout → conv 32@5×5 → ELU → BN → dropout → conv 16@5×5 → (SAEV, Finn: BN | ConvAE: ELU) → dropout

Each model maps images [B, 3, H, W] float in [0, 1] to features with ``encode`` and back with
``decode``, and scores a triplet of consecutive frames [3, B, 3, H, W] with ``loss`` (SPEC §7, see
losses.py). ``config()`` returns the constructor arguments a checkpoint needs to rebuild the model.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from gj_warp.errors import ConfigError
from gj_warp.sae.losses import code_loss, saev_loss
from gj_warp.sae.spatial import distance_maps, flatten_keypoints, spatial_keypoints, split_features

ENCODER_SHRINK = 6 + 4 + 4
"""Pixels lost per axis by the three valid convolutions (7×7, 5×5, 5×5)."""


MIN_KEYPOINT_IMAGE_SIZE = ENCODER_SHRINK + 3
"""The smallest frames a soft-argmax model (SAEV, Finn) takes: 3x3 feature maps. On 2x2 maps (16-pixel frames) a
point can sit a whole grid unit from every pixel centre, and the presence's window exp(-(8 d)²) is then
exp(-64) ≈ 1.6e-28 an axis, whose product underflows float32: presence 0/0 = NaN, and every 16-pixel run ended in
'non-finite training loss' (measured: saev and finn NaN by step 10 at 16, finite at 17; convae fine at 16)."""


def min_image_size(model: str) -> int:
    """The smallest image_size a model of name ``model`` ('saev', 'finn', 'convae') trains on."""
    return MIN_KEYPOINT_IMAGE_SIZE if model.lower() in ("saev", "finn") else 16


def _check_config(model: str, image_size: int, dropout: float) -> None:
    low = min_image_size(model)
    if isinstance(image_size, bool) or not isinstance(image_size, int) or not low <= image_size <= 1024:
        raise ConfigError(f"{model}.image_size = {image_size!r} is out of range; allowed: integers in [{low}, 1024]")
    if not 0.0 <= dropout < 1.0:
        raise ConfigError(f"{model}.dropout = {dropout!r} is out of range; allowed: [0, 1)")


class EncoderConvs(nn.Module):
    """The three valid convolutions shared by every model; ``last`` picks what follows the third."""

    def __init__(self, dropout: float = 0.2, last: str = "batchnorm"):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7)
        self.bn1 = nn.BatchNorm2d(64)
        self.conv2 = nn.Conv2d(64, 32, 5)
        self.bn2 = nn.BatchNorm2d(32)
        self.conv3 = nn.Conv2d(32, 16, 5)
        self.bn3 = nn.BatchNorm2d(16) if last == "batchnorm" else None
        self.last = last
        self.dropout = nn.Dropout(dropout)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        h = self.dropout(self.bn1(F.elu(self.conv1(images))))
        h = self.dropout(self.bn2(F.elu(self.conv2(h))))
        h = self.conv3(h)
        h = self.bn3(h) if self.bn3 is not None else F.elu(h)
        return self.dropout(h)


class _Autoencoder(nn.Module):
    """What the models share: input checks, the triplet forward and the config."""

    name = "autoencoder"

    def __init__(self, image_size: int, dropout: float):
        super().__init__()
        _check_config(type(self).__name__, image_size, dropout)
        self.image_size = image_size
        self.dropout_p = dropout

    @property
    def feature_dim(self) -> int:
        raise NotImplementedError

    def check_images(self, images: torch.Tensor) -> None:
        """Raise a ConfigError unless images is a float [B, 3, image_size, image_size] tensor."""
        size = self.image_size
        if (
            not isinstance(images, torch.Tensor)
            or images.ndim != 4
            or tuple(images.shape[1:]) != (3, size, size)
            or not images.is_floating_point()
        ):
            got = f"{tuple(images.shape)} {images.dtype}" if isinstance(images, torch.Tensor) else type(images).__name__
            raise ConfigError(
                f"{type(self).__name__} expects images of shape (B, 3, {size}, {size}), float in [0, 1]; got {got}"
            )

    def check_triplet(self, triplet: torch.Tensor) -> None:
        """Raise a ConfigError unless triplet is [3, B, 3, H, W] (frames t−1, t, t+1)."""
        if not isinstance(triplet, torch.Tensor) or triplet.ndim != 5 or triplet.shape[0] != 3:
            got = tuple(triplet.shape) if isinstance(triplet, torch.Tensor) else type(triplet).__name__
            raise ConfigError(f"{type(self).__name__}.loss expects a triplet of shape (3, B, 3, H, W); got {got}")
        self.check_images(triplet[0])

    def config(self) -> dict:
        """Constructor arguments, for checkpoints."""
        return {"image_size": self.image_size, "dropout": self.dropout_p}


class SAEV(_Autoencoder):
    """The thesis' spatial autoencoder variant: 16 × (x, y, ρ) = 48 features, distance-map decoder."""

    name = "saev"

    def __init__(self, image_size: int = 96, dropout: float = 0.2, temperature_init: float = 1.0):
        super().__init__(image_size, dropout)
        self.temperature_init = float(temperature_init)
        self.encoder = EncoderConvs(dropout, last="batchnorm")
        self.temperature = nn.Parameter(torch.tensor(self.temperature_init))
        self.dec_conv1 = nn.Conv2d(16, 16, 5, padding=2)
        self.dec_bn1 = nn.BatchNorm2d(16)
        self.dec_conv2 = nn.Conv2d(16, 32, 5, padding=2)
        self.dec_bn2 = nn.BatchNorm2d(32)
        self.dec_conv3 = nn.Conv2d(32, 3, 7, padding=3)
        # A fresh decoder outputs exactly its bias (which the trainer sets to the mean frame), so learning
        # starts from the mean image instead of from tanh noise of ±0.5 over it.
        nn.init.zeros_(self.dec_conv3.weight)
        nn.init.zeros_(self.dec_conv3.bias)
        self.output_bias = nn.Parameter(torch.zeros(3, image_size, image_size))

    @property
    def feature_dim(self) -> int:
        return 3 * self.encoder.conv3.out_channels

    def keypoints(self, images: torch.Tensor) -> torch.Tensor:
        """[B, 3, H, W] -> [B, 16, 3] points (x, y, ρ)."""
        self.check_images(images)
        return spatial_keypoints(self.encoder(images), self.temperature)

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """[B, 3, H, W] in [0, 1] -> [B, 48] features (x, y, ρ per point)."""
        return flatten_keypoints(self.keypoints(images))

    def decode(self, features: torch.Tensor) -> torch.Tensor:
        """[B, 48] -> [B, 3, H, W] reconstruction (tanh plus the learnt output bias)."""
        h = distance_maps(features, self.image_size, self.image_size)
        h = self.dec_bn1(F.elu(self.dec_conv1(h)))
        h = self.dec_bn2(F.elu(self.dec_conv2(h)))
        return torch.tanh(self.dec_conv3(h)) + self.output_bias

    def loss(self, triplet: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """SPEC §7 loss of a triplet [3, B, 3, H, W]; the three frames go through the encoder as one batch."""
        self.check_triplet(triplet)
        batch = triplet.shape[1]
        features = self.encode(triplet.flatten(0, 1)).view(3, batch, -1)
        points, presence = split_features(features.flatten(0, 1))
        reconstruction = self.decode(features[1])
        return saev_loss(reconstruction, triplet[1], points.view(3, batch, -1, 2), presence.view(3, batch, -1)[1])

    def config(self) -> dict:
        return {**super().config(), "temperature_init": self.temperature_init}


class ConvAE(_Autoencoder):
    """The comparison autoencoder: the same convolutions → ELU → flatten → dense 512 ELU, and back.

    At 96×96 the two dense layers hold 82·82·16·512 + 512·96·96·16 ≈ 131M weights (0.5 GB), as in
    the original code; a smaller image_size makes a small model for tests.
    """

    name = "convae"

    def __init__(self, image_size: int = 96, dropout: float = 0.2, code_dim: int = 512):
        super().__init__(image_size, dropout)
        if isinstance(code_dim, bool) or not isinstance(code_dim, int) or code_dim < 1:
            raise ConfigError(f"ConvAE.code_dim = {code_dim!r} is out of range; allowed: integers >= 1")
        self.code_dim = code_dim
        side = image_size - ENCODER_SHRINK
        self.encoder = EncoderConvs(dropout, last="elu")
        self.enc_dense = nn.Linear(16 * side * side, code_dim)
        self.dec_dense = nn.Linear(code_dim, 16 * image_size * image_size)
        self.dec_bn0 = nn.BatchNorm2d(16)
        self.dec_conv1 = nn.Conv2d(16, 32, 5, padding=2)
        self.dec_bn1 = nn.BatchNorm2d(32)
        self.dec_conv2 = nn.Conv2d(32, 3, 7, padding=3)

    @property
    def feature_dim(self) -> int:
        return self.code_dim

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """[B, 3, H, W] in [0, 1] -> [B, 512] code."""
        self.check_images(images)
        return F.elu(self.enc_dense(self.encoder(images).flatten(1)))

    def decode(self, features: torch.Tensor) -> torch.Tensor:
        """[B, 512] -> [B, 3, H, W] reconstruction in (-1, 1)."""
        h = self.dec_dense(features).view(-1, 16, self.image_size, self.image_size)
        h = self.dec_bn1(F.elu(self.dec_conv1(self.dec_bn0(h))))
        return torch.tanh(self.dec_conv2(h))

    def loss(self, triplet: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """MSE + 0.001·smooth(code) of a triplet [3, B, 3, H, W]."""
        self.check_triplet(triplet)
        batch = triplet.shape[1]
        codes = self.encode(triplet.flatten(0, 1)).view(3, batch, -1)
        return code_loss(self.decode(codes[1]), triplet[1], codes)

    def config(self) -> dict:
        return {**super().config(), "code_dim": self.code_dim}


class Finn(_Autoencoder):
    """Finn et al.'s deep spatial autoencoder: the SAEV encoder (α init 7), one dense sigmoid decoder."""

    name = "finn"

    def __init__(self, image_size: int = 96, dropout: float = 0.2, temperature_init: float = 7.0):
        super().__init__(image_size, dropout)
        self.temperature_init = float(temperature_init)
        self.encoder = EncoderConvs(dropout, last="batchnorm")
        self.temperature = nn.Parameter(torch.tensor(self.temperature_init))
        self.dec_dense = nn.Linear(48, 3 * image_size * image_size)

    @property
    def feature_dim(self) -> int:
        return 3 * self.encoder.conv3.out_channels

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """[B, 3, H, W] in [0, 1] -> [B, 48] features (x, y, ρ per point)."""
        self.check_images(images)
        return flatten_keypoints(spatial_keypoints(self.encoder(images), self.temperature))

    def decode(self, features: torch.Tensor) -> torch.Tensor:
        """[B, 48] -> [B, 3, H, W] reconstruction in (0, 1)."""
        return torch.sigmoid(self.dec_dense(features)).view(-1, 3, self.image_size, self.image_size)

    def loss(self, triplet: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """MSE + 0.001·smooth of the 2-D points of a triplet [3, B, 3, H, W]."""
        self.check_triplet(triplet)
        batch = triplet.shape[1]
        features = self.encode(triplet.flatten(0, 1)).view(3, batch, -1)
        points, _ = split_features(features.flatten(0, 1))
        return code_loss(self.decode(features[1]), triplet[1], points.reshape(3, batch, -1))

    def config(self) -> dict:
        return {**super().config(), "temperature_init": self.temperature_init}


MODELS: dict[str, type[_Autoencoder]] = {"saev": SAEV, "convae": ConvAE, "finn": Finn}


def build_model(name: str, **kwargs) -> _Autoencoder:
    """A fresh model by name ('saev', 'convae', 'finn')."""
    if name not in MODELS:
        raise ConfigError(f"model = {name!r} is not allowed; choose one of {', '.join(map(repr, MODELS))}")
    return MODELS[name](**kwargs)
