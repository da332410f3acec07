"""Diagonal Gaussian mixtures over z: log-likelihood (logsumexp) and tempered sampling."""

from __future__ import annotations

import math

import torch


def gmm_log_prob(z: torch.Tensor, mu: torch.Tensor, log_sigma: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
    """log p(z) under a K-component diagonal mixture.

    z: (..., N); mu, log_sigma: (..., K, N); log_pi: (..., K) normalised log weights -> (...,).
    """
    z = z.unsqueeze(-2)
    log_normal = (-0.5 * ((z - mu) / log_sigma.exp()).pow(2) - log_sigma - 0.5 * math.log(2 * math.pi)).sum(-1)
    return torch.logsumexp(log_pi + log_normal, dim=-1)


def gmm_nll(z: torch.Tensor, mu: torch.Tensor, log_sigma: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
    """Mean negative log-likelihood per latent dimension (a scalar); shapes as gmm_log_prob."""
    return -gmm_log_prob(z, mu, log_sigma, log_pi).mean() / z.shape[-1]


def gmm_sample(mu: torch.Tensor, log_sigma: torch.Tensor, log_pi: torch.Tensor, temperature: float = 1.0,
               generator: torch.Generator | None = None) -> torch.Tensor:
    """Draw z from the mixture with a temperature: the weights become softmax(log_pi / tau) and
    sigma is scaled by sqrt(tau). As tau -> 0 this returns the most likely component's mean.

    mu, log_sigma: (B, K, N); log_pi: (B, K) -> z: (B, N).
    """
    if temperature <= 0:
        index = log_pi.argmax(-1)
        return mu[torch.arange(mu.shape[0]), index]
    probs = torch.softmax(log_pi / temperature, dim=-1)
    index = torch.multinomial(probs, 1, generator=generator).squeeze(-1)
    rows = torch.arange(mu.shape[0])
    noise = torch.randn(mu[rows, index].shape, generator=generator, dtype=mu.dtype, device=mu.device)
    return mu[rows, index] + noise * log_sigma[rows, index].exp() * math.sqrt(temperature)
