"""Training throughput on this CPU: VAE images/s and MDRNN frames/s, thesis and tiny sizes.

    python benchmarks/train_speed.py
    python benchmarks/train_speed.py --steps 10 --threads 2

Times full optimisation steps (forward, backward, Adam) on random inputs of the real shapes,
after warm-up steps, with the trainers' own loss functions.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch

from worldplan.models.mdrnn import MDRNN, mdrnn_loss
from worldplan.models.vae import ConvVAE, vae_loss


def time_steps(step, steps: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - start) / steps


def vae_rate(n_z: int, batch: int, steps: int) -> float:
    model = ConvVAE(n_z)
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    x = torch.rand(batch, 3, 64, 64)

    def step():
        recon, mu, logvar = model(x)
        loss = vae_loss(recon, x, mu, logvar)[0]
        opt.zero_grad()
        loss.backward()
        opt.step()

    return batch / time_steps(step, steps)


def mdrnn_rate(n_z: int, hidden: int, seq_len: int, batch: int, steps: int) -> float:
    model = MDRNN(n_z, hidden, 5)
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    z, a = torch.randn(batch, seq_len, n_z), torch.rand(batch, seq_len, 3)
    z_next, r, d = torch.randn(batch, seq_len, n_z), torch.randn(batch, seq_len), torch.zeros(batch, seq_len)

    def step():
        pred, _ = model(z, a)
        loss = mdrnn_loss(pred, z_next, r, d)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    return batch * seq_len / time_steps(step, steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    for label, n_z, batch in (("thesis (N_z 64)", 64, 32), ("tiny (N_z 32)", 32, 16)):
        print(f"VAE   {label:<38} batch {batch:>3}: {vae_rate(n_z, batch, args.steps):8.0f} images/s")
    for label, n_z, hidden, seq_len, batch in (("thesis (N_z 64, 512 units, seq 500)", 64, 512, 500, 16),
                                               ("thesis F (N_z 32, 256 units, seq 64)", 32, 256, 64, 16),
                                               ("tiny (N_z 32, 32 units, seq 16)", 32, 32, 16, 4)):
        rate = mdrnn_rate(n_z, hidden, seq_len, batch, args.steps)
        print(f"MDRNN {label:<38} batch {batch:>3}: {rate:8.0f} frames/s")


if __name__ == "__main__":
    main()
