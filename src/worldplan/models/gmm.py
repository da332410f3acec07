"""Diagonal Gaussian mixtures over z: the log-likelihood (logsumexp) and the NLL the MDRNN trains on."""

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
