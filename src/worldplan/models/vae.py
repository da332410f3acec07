"""ConvVAE (thesis 4.4.1): 64x64x3 frames <-> latent vectors z of size N_z."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


class ConvVAE(nn.Module):
    """Encoder conv 32-64-128-256 (4x4, stride 2, ReLU) -> mu, logvar; decoder dense -> 1024 ->
    deconv 128 k5, 64 k5, 32 k6, 3 k6 (stride 2), sigmoid. Images are float in [0, 1], (B, 3, 64, 64)."""

    def __init__(self, n_z: int = 32):
        super().__init__()
        self.n_z = n_z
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
        return {"n_z": self.n_z}

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (B, 3, 64, 64) in [0, 1] -> mu, logvar: (B, N_z)."""
        h = self.encoder(x)
        return self.to_mu(h), self.to_logvar(h)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z: (B, N_z) -> reconstruction (B, 3, 64, 64) in [0, 1]."""
        return self.decoder(self.from_z(z).view(-1, 1024, 1, 1))

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None):
        """Reparameterised pass: returns (reconstruction, mu, logvar)."""
        mu, logvar = self.encode(x)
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
        return self.decode(z).permute(0, 2, 3, 1).clamp(0, 1).mul(255).round().byte().numpy()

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


def vae_loss(recon: torch.Tensor, x: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor,
             kl_weight: float = 1.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-image summed MSE + kl_weight * KL(q(z|x) || N(0, I)), averaged over the batch.

    Returns (loss, mse, kl), each a scalar; mse is the per-image sum of squared errors."""
    mse = F.mse_loss(recon, x, reduction="none").flatten(1).sum(1).mean()
    kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(1)).mean()
    return mse + kl_weight * kl, mse, kl
