"""ConvVAE (thesis 4.4.1): 64x64x3 frames <-> latent vectors z of size N_z.

With ``road_gain`` > 1 the VAE sees the road's shading stretched (:func:`stretch_road`): the
game draws each new tile in one of three grays (100, 102 or 105 of 255 in a 64x64 frame, tile
after tile) and paints a tile the flat 100 once the car has touched it, so the striped road ahead
is road that still pays and the flat road is road already driven. A VAE trained on the raw pixels
reconstructs the road as one smooth gray and loses that cue; stretched, it is an obvious pattern.
The stretch is part of the model: ``encode`` applies it, the reconstruction target is the
stretched frame (:meth:`ConvVAE.target`) and decoded frames show the road stretched.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

ROAD_FLAT = 100 / 255  # the road's flat gray in a 64x64 frame: a visited tile, or every third new one
ROAD_LEVELS = (98.5 / 255, 106.5 / 255)  # the grays of the road's tiles, new (100, 102, 105) and visited (100)


def stretch_road(x: torch.Tensor, gain: float) -> torch.Tensor:
    """Frames x (B, 3, H, W) in [0, 1] -> the same with the road's shading multiplied by ``gain``
    around its flat gray: pixels whose channels agree within 1.5/255 and whose gray lies in
    ``ROAD_LEVELS`` become ROAD_FLAT + gain (x - ROAD_FLAT); every other pixel is kept."""
    if gain == 1.0:
        return x
    gray = (x.amax(1, keepdim=True) - x.amin(1, keepdim=True)) <= 1.5 / 255
    level = x.mean(1, keepdim=True)
    road = gray & (level >= ROAD_LEVELS[0]) & (level <= ROAD_LEVELS[1])
    return torch.where(road, (ROAD_FLAT + gain * (x - ROAD_FLAT)).clamp(0.0, 1.0), x)


class ConvVAE(nn.Module):
    """Encoder conv 32-64-128-256 (4x4, stride 2, ReLU) -> mu, logvar; decoder dense -> 1024 ->
    deconv 128 k5, 64 k5, 32 k6, 3 k6 (stride 2), sigmoid. Images are float in [0, 1], (B, 3, 64, 64).
    ``road_gain``: the stretch of the road's shading it sees (1: the raw frames)."""

    def __init__(self, n_z: int = 32, road_gain: float = 1.0):
        super().__init__()
        if not road_gain >= 1.0:
            raise ValueError(f"road_gain must be at least 1, got {road_gain}")
        self.n_z, self.road_gain = n_z, float(road_gain)
        self.encoder = nn.Sequential(
            nn.Conv2d(3, 32, 4, stride=2), nn.ReLU(),
            nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),
            nn.Conv2d(64, 128, 4, stride=2), nn.ReLU(),
            nn.Conv2d(128, 256, 4, stride=2), nn.ReLU(),
            nn.Flatten(),
        )
        self.to_mu = nn.Linear(1024, n_z)
        self.to_logvar = nn.Linear(1024, n_z)
        self.from_z = nn.Linear(n_z, 1024)
        self.decoder = nn.Sequential(
            nn.ConvTranspose2d(1024, 128, 5, stride=2), nn.ReLU(),
            nn.ConvTranspose2d(128, 64, 5, stride=2), nn.ReLU(),
            nn.ConvTranspose2d(64, 32, 6, stride=2), nn.ReLU(),
            nn.ConvTranspose2d(32, 3, 6, stride=2), nn.Sigmoid(),
        )

    def arch(self) -> dict:
        return {"n_z": self.n_z} | ({"road_gain": self.road_gain} if self.road_gain != 1.0 else {})

    def target(self, x: torch.Tensor) -> torch.Tensor:
        """Frames x (B, 3, 64, 64) in [0, 1] -> what the VAE sees of them and reconstructs (same shape)."""
        return stretch_road(x, self.road_gain)

    def encode(self, x: torch.Tensor, seen: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (B, 3, 64, 64) in [0, 1], raw frames (with ``seen``: already :meth:`target`'s) ->
        mu, logvar: (B, N_z)."""
        h = self.encoder(x if seen else self.target(x))
        return self.to_mu(h), self.to_logvar(h)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z: (B, N_z) -> reconstruction (B, 3, 64, 64) in [0, 1], of :meth:`target`'s frames."""
        return self.decoder(self.from_z(z).view(-1, 1024, 1, 1))

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None, seen: bool = False):
        """Reparameterised pass over frames x (raw, or with ``seen`` :meth:`target`'s, as
        :meth:`encode` takes them): returns (reconstruction, mu, logvar)."""
        mu, logvar = self.encode(x, seen)
        # Noise comes from the generator's device (the CPU in training), so runs on CPU and GPU draw alike.
        device = generator.device if generator is not None else mu.device
        eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype, device=device).to(mu.device)
        return self.decode(mu + eps * torch.exp(0.5 * logvar)), mu, logvar

    @torch.no_grad()
    def encode_frame(self, frame: np.ndarray) -> torch.Tensor:
        """One (64, 64, 3) uint8 frame -> its posterior mean (1, N_z)."""
        return self.encode(to_input(torch.from_numpy(np.ascontiguousarray(frame)[None].copy())))[0]

    @torch.no_grad()
    def decode_frames(self, z: torch.Tensor) -> np.ndarray:
        """z (B, N_z) -> decoded frames (B, 64, 64, 3) uint8."""
        return to_frames(self.decode(z))

    @torch.no_grad()
    def encode_frames(self, frames: torch.Tensor, batch_size: int = 256) -> tuple[torch.Tensor, torch.Tensor]:
        """Whole episodes at once: frames (T, 64, 64, 3) uint8 -> mu, logvar: (T, N_z)."""
        mus, logvars = [], []
        for start in range(0, len(frames), batch_size):
            mu, logvar = self.encode(to_input(frames[start:start + batch_size]))
            mus.append(mu)
            logvars.append(logvar)
        return torch.cat(mus), torch.cat(logvars)


def to_input(frames: torch.Tensor) -> torch.Tensor:
    """(B, 64, 64, 3) uint8 -> (B, 3, 64, 64) float in [0, 1]."""
    return frames.permute(0, 3, 1, 2).float().div_(255.0)


def to_frames(x: torch.Tensor) -> np.ndarray:
    """(B, 3, 64, 64) float in [0, 1] -> (B, 64, 64, 3) uint8, the inverse of :func:`to_input`."""
    return x.permute(0, 2, 3, 1).clamp(0, 1).mul(255).round().byte().numpy()


HUD_ROWS = 8  # the bottom 8 of 64 rows: the game's indicator strip (5/40 of the window), true speed among them


def pixel_weights(x: torch.Tensor, hud_weight: float = 1.0, edge_weight: float = 0.0,
                  edge_threshold: float = 8 / 255) -> torch.Tensor | None:
    """Reconstruction weight of every pixel of the targets x (B, 3, 64, 64), or None for all
    ones: ``hud_weight`` on the indicator strip, and 1 + ``edge_weight`` on pixels that differ from
    a neighbour by more than ``edge_threshold`` in some channel (road edges, the grass squares'
    borders, the bars of the strip). Returns (B, 1, 64, 64)."""
    if hud_weight == 1.0 and edge_weight == 0.0:
        return None
    weight = torch.ones(x.shape[0], 1, *x.shape[2:], dtype=x.dtype, device=x.device)
    if edge_weight:
        dx = (x[..., :, 1:] - x[..., :, :-1]).abs().amax(1, keepdim=True) > edge_threshold
        dy = (x[..., 1:, :] - x[..., :-1, :]).abs().amax(1, keepdim=True) > edge_threshold
        edge = torch.zeros_like(weight, dtype=torch.bool)
        edge[..., :, 1:] |= dx
        edge[..., :, :-1] |= dx
        edge[..., 1:, :] |= dy
        edge[..., :-1, :] |= dy
        weight = weight + edge_weight * edge
    if hud_weight != 1.0:
        weight[..., -HUD_ROWS:, :] *= hud_weight
    return weight


def vae_loss(recon: torch.Tensor, x: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor,
             kl_weight: float = 1.0, kl_tolerance: float = 0.0, weights: torch.Tensor | None = None
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-image summed (weighted) squared error + kl_weight * max(KL, kl_tolerance * N_z): each
    image's KL of q(z|x) against N(0, I), floored per image as World Models' "free bits" do;
    averaged over the batch. ``weights`` (B, 1, H, W) from :func:`pixel_weights` or None.

    Returns (loss, mse, kl), each a scalar; mse is the per-image sum of unweighted squared errors
    (comparable across weightings) and kl the unfloored KL."""
    squared = F.mse_loss(recon, x, reduction="none")
    mse = squared.flatten(1).sum(1).mean()
    fit = mse if weights is None else (squared * weights).flatten(1).sum(1).mean()
    kl = -0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(1)  # (B,)
    return fit + kl_weight * kl.clamp_min(kl_tolerance * mu.shape[1]).mean(), mse, kl.mean()
