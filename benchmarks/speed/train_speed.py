"""Training throughput on this CPU: VAE images/s and MDRNN frames/s, thesis and tiny sizes.

    python benchmarks/speed/train_speed.py
    python benchmarks/speed/train_speed.py --steps 10 --threads 2
    python benchmarks/speed/train_speed.py --vae-variants --rounds 3 --steps 10

Times full optimisation steps (forward, backward, Adam) on random inputs of the real shapes,
after warm-up steps, with the trainers' own loss functions.

``--vae-variants``: the training step of ``worldplan train-vae`` (the weighted objective,
gradient clipping, Adam) on the same random batches of 32 frames per memory layout and precision:
float32 (the default), channels_last, bfloat16 autocast, and both. The variants take turns,
round by round, so that a busy machine slows them alike; the table gives images a second (median
over rounds) and each variant's ratio to float32, with the CPU's model and flags in the header.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import statistics
import time

import torch

from worldplan.config import VaeConfig
from worldplan.models.mdrnn import MDRNN, mdrnn_loss
from worldplan.models.vae import ConvVAE, vae_loss
from worldplan.planning.precision import cpu_summary
from worldplan.training.vae import objective

VAE_VARIANTS = {"float32": (False, False), "channels_last": (True, False), "bfloat16 autocast": (False, True),
                "channels_last + bfloat16": (True, True)}


def time_steps(step, steps: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - start) / steps


def vae_rate(n_z: int, batch: int, steps: int, warmup: int) -> float:
    model = ConvVAE(n_z)
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    x = torch.rand(batch, 3, 64, 64)

    def step():
        recon, mu, logvar = model(x)
        loss = vae_loss(recon, x, mu, logvar)[0]
        opt.zero_grad()
        loss.backward()
        opt.step()

    return batch / time_steps(step, steps, warmup)


def mdrnn_rate(n_z: int, hidden: int, seq_len: int, batch: int, steps: int, warmup: int) -> float:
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

    return batch * seq_len / time_steps(step, steps, warmup)


def vae_variant_step(channels_last: bool, bf16: bool, vae: VaeConfig, x: list[torch.Tensor]):
    """One train-vae step per call, cycling through the batches ``x``, in one layout and precision."""
    torch.manual_seed(0)
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    model = ConvVAE(vae.n_z).to(memory_format=fmt)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(0)
    batches = iter(())

    def step() -> None:
        nonlocal batches
        batch = next(batches, None)
        if batch is None:
            batches = iter(x)
            batch = next(batches)
        batch = batch.contiguous(memory_format=fmt)
        with torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext():
            recon, mu, logvar = model(batch, generator=generator)
        loss, _, _ = objective(recon.float(), batch, mu.float(), logvar.float(), vae)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
    return step


def vae_variants(rounds: int, steps: int, warmup: int, batch: int = 32) -> None:
    vae = VaeConfig(n_z=64, hud_weight=10.0, edge_weight=2.0, kl_tolerance=0.5)
    x = [torch.rand(batch, 3, 64, 64, generator=torch.Generator().manual_seed(i)) for i in range(steps)]
    variants = {name: vae_variant_step(cl, bf16, vae, x) for name, (cl, bf16) in VAE_VARIANTS.items()}
    for step in variants.values():  # warm-up: oneDNN picks its kernels on the first calls
        time_steps(step, 1, warmup=warmup)
    rates: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(rounds):  # the variants take turns, round by round
        for name, step in variants.items():
            rates[name].append(batch / time_steps(step, steps, warmup=0))
    print(f"# {cpu_summary()}; torch {torch.__version__}, {torch.get_num_threads()} threads; "
          f"batch {batch}, {rounds} rounds x {steps} steps")
    base = statistics.median(rates["float32"])
    print("| variant | images / s (median) | ratio to float32 |")
    print("| --- | ---: | ---: |")
    for name, values in rates.items():
        print(f"| {name} | {statistics.median(values):.0f} | {statistics.median(values) / base:.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps before each timing (oneDNN picks "
                        "its kernels on the first calls)")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--vae-variants", action="store_true",
                        help="the VAE training step per memory layout and precision, side by side")
    parser.add_argument("--rounds", type=int, default=3, help="--vae-variants: rounds of --steps steps per variant")
    parser.add_argument("--batch", type=int, default=32, help="--vae-variants: frames per batch")
    parser.add_argument("--tiny-only", action="store_true", help="only the tiny sizes (a check in seconds)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.vae_variants:
        vae_variants(args.rounds, args.steps, args.warmup, args.batch)
        return
    torch.manual_seed(0)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    for label, n_z, batch in (("thesis (N_z 64)", 64, 32), ("tiny (N_z 32)", 32, 16))[1 if args.tiny_only else 0:]:
        print(f"VAE   {label:<38} batch {batch:>3}: {vae_rate(n_z, batch, args.steps, args.warmup):8.0f} images/s")
    sizes = (("thesis (N_z 64, 512 units, seq 500)", 64, 512, 500, 16),
             ("thesis F (N_z 32, 256 units, seq 64)", 32, 256, 64, 16),
             ("tiny (N_z 32, 32 units, seq 16)", 32, 32, 16, 4))
    for label, n_z, hidden, seq_len, batch in sizes[2 if args.tiny_only else 0:]:
        rate = mdrnn_rate(n_z, hidden, seq_len, batch, args.steps, args.warmup)
        print(f"MDRNN {label:<38} batch {batch:>3}: {rate:8.0f} frames/s")


if __name__ == "__main__":
    main()
