"""How fast the ConvVAE trains on this CPU, per memory layout and precision (issue 17, item 3).

    python benchmarks/vae_train_speed.py                 # 3 rounds of 10 steps per variant
    python benchmarks/vae_train_speed.py --rounds 5 --steps 20 --threads 2

Each variant runs the training step of ``worldplan train-vae`` (the weighted objective, backward,
gradient clipping, Adam) on the same random batches of 32 frames: float32 (the default),
channels_last, bfloat16 autocast, and both. The variants take turns, round by round, so that a
busy machine slows them alike; the table gives images a second (median over rounds) and each
variant's ratio to float32, with the CPU's model and flags in the header.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import torch

from worldplan.config import VaeConfig
from worldplan.models.vae import ConvVAE
from worldplan.planning.precision import cpu_summary
from worldplan.training.vae import objective

VARIANTS = {"float32": (False, False), "channels_last": (True, False), "bfloat16 autocast": (False, True),
            "channels_last + bfloat16": (True, True)}


def make_step(channels_last: bool, bf16: bool, vae: VaeConfig, seed: int):
    torch.manual_seed(seed)
    model = ConvVAE(64)
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    model = model.to(memory_format=fmt)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(seed)

    def step(x: torch.Tensor) -> None:
        x = x.contiguous(memory_format=fmt)
        cast = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
        with cast:
            recon, mu, logvar = model(x, generator=generator)
        loss, _, _ = objective(recon.float(), x, mu.float(), logvar.float(), vae)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=10, help="training steps per variant and round")
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    vae = VaeConfig(n_z=64, hud_weight=10.0, edge_weight=2.0, kl_tolerance=0.5)
    steps = {name: make_step(cl, bf16, vae, seed=0) for name, (cl, bf16) in VARIANTS.items()}
    batches = [torch.rand(args.batch, 3, 64, 64, generator=torch.Generator().manual_seed(i))
               for i in range(args.steps)]
    for step in steps.values():  # warm-up: oneDNN picks its kernels on the first calls
        for x in batches[:3]:
            step(x)
    rates: dict[str, list[float]] = {name: [] for name in VARIANTS}
    for _ in range(args.rounds):
        for name, step in steps.items():
            start = time.perf_counter()
            for x in batches:
                step(x)
            rates[name].append(args.steps * args.batch / (time.perf_counter() - start))
    print(f"# {cpu_summary()}; torch {torch.__version__}, {args.threads} threads; "
          f"batch {args.batch}, {args.rounds} rounds x {args.steps} steps")
    base = statistics.median(rates["float32"])
    print("| variant | images / s (median) | ratio to float32 |")
    print("| --- | ---: | ---: |")
    for name, values in rates.items():
        rate = statistics.median(values)
        print(f"| {name} | {rate:.0f} | {rate / base:.2f} |")


if __name__ == "__main__":
    main()
