"""How fast does the VAE train? Images per second of one training step, per setting, against
the float32 path in the same run.

    python benchmarks/vae_speed.py [--data runs/birdview-50k] [--threads 1] [--batch-sizes 64,128,256]
                                   [--repeats 9] [--steps 3] [--seed 0]

A training step is `drlurban.vae.training.train_step` (uint8 batch -> float, forward, the
loss, backward, Adam), the very function `train-vae` runs. Settings: float32 (the baseline,
NCHW), channels-last, bfloat16 autocast, both, and both with glibc's malloc told to keep
freed memory (what `train-vae` does on the CPU; the other settings run with glibc's initial
thresholds, 128 KiB; the thresholds are set, and one untimed step run, whenever the timings
switch between the two), at each batch size. The settings are timed interleaved (repeat r times each setting in turn, `--steps` steps each), so that other
load on the machine falls on all of them alike; a setting's speed is the median over the
repeats, and its ratio is against float32 NCHW at batch 128 (train-vae's default) timed in
the same run. Both per second of wall-clock time and per second of the process's CPU time
(`time.process_time`, all its threads): on a shared machine the wall clock also counts the
time other processes held the core, the CPU time does not (it still feels their cache
traffic). Without --data the batches are random bird-view-like uint8 images (the speed
of the step does not depend on the pictures); with --data, the first images of a dataset.

With --gradients WEIGHTS (a trained VAE) and --data, it instead compares one bf16 step with the
float32 one on the same batch of real bird-views and the same noise: the loss terms, the
cosine between the two gradients (over all weights, and the lowest per weight tensor) and
their relative difference in norm. That checks the bf16 step where the pictures have their
small vehicles, which a few epochs from scratch do not reach yet.

For two runs side by side, start the benchmark twice at once with `--threads 1`, or once
with `--threads 2` to compare one run on both cores.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import statistics
import sys
import time

import numpy as np
import torch

import record

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from drlurban.vae.model import VAE  # noqa: E402
from drlurban.vae.training import keep_freed_memory, train_step  # noqa: E402

BASELINE = ("fp32", 128)
PRECISIONS = {  # name: (bf16, channels_last, keep freed memory)
    "fp32": (False, False, False),
    "fp32+channels_last": (False, True, False),
    "bf16": (True, False, False),
    "bf16+channels_last": (True, True, False),
    "bf16+channels_last+keep_memory": (True, True, True),
}
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
GLIBC_DEFAULT = 128 * 1024  # glibc's initial mmap and trim thresholds


def set_malloc(keep: bool) -> None:
    """`train-vae`'s malloc settings on the CPU (keep_freed_memory), or glibc's initial ones."""
    if keep:
        keep_freed_memory()
    else:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(M_MMAP_THRESHOLD, GLIBC_DEFAULT)
        libc.mallopt(M_TRIM_THRESHOLD, GLIBC_DEFAULT)


def images(args, n: int) -> np.ndarray:
    if args.data:
        from drlurban.vae import dataset

        return dataset.load(args.data, n)
    rng = np.random.default_rng(args.seed)
    palette = np.array([(0, 0, 0), (128, 128, 128), (0, 0, 255), (0, 255, 0), (255, 0, 0)], dtype=np.uint8)
    return palette[rng.choice(len(palette), size=(n, 64, 64), p=[0.4, 0.4, 0.1, 0.07, 0.03])]


def make_step(vae, optimizer, batches, bf16, memory_format):
    def step():
        for x in batches:
            train_step(vae, optimizer, x, bf16=bf16, memory_format=memory_format)

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=None, help="a bird-view dataset folder (default: random images)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch-sizes", default="64,128,256")
    parser.add_argument("--precisions", default=",".join(PRECISIONS), help=f"any of {list(PRECISIONS)}")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--steps", type=int, default=3, help="training steps per timing")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gradients", default=None, metavar="WEIGHTS", help="a trained VAE: compare bf16 and fp32 gradients")
    record.add_argument(parser)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.gradients:
        if not args.data:
            raise SystemExit("--gradients needs --data (real bird-views)")
        with record.recording(args, "vae_speed_gradients", script="vae_speed.py") as run:
            compare_gradients(args, run)
        return
    with record.recording(args, "vae_speed") as run:
        measure(args, run)


def measure(args: argparse.Namespace, run: record.Run) -> None:
    batch_sizes = [int(b) for b in args.batch_sizes.split(",")]
    precisions = [p.strip() for p in args.precisions.split(",")]
    unknown = [p for p in precisions if p not in PRECISIONS]
    if unknown:
        raise SystemExit(f"unknown precision(s) {unknown}; accepted: {list(PRECISIONS)}")
    keys = [(p, b) for p in precisions for b in batch_sizes]
    if BASELINE not in keys:
        keys.insert(0, BASELINE)
    data = torch.as_tensor(images(args, max(b for _, b in keys) * args.steps))

    runs = {}
    for precision, batch in keys:
        bf16, channels_last, keep = PRECISIONS[precision]
        memory_format = torch.channels_last if channels_last else torch.contiguous_format
        torch.manual_seed(args.seed)
        vae = VAE().to(memory_format=memory_format)
        optimizer = torch.optim.Adam(vae.parameters(), lr=1e-4)
        batches = [data[i * batch : (i + 1) * batch] for i in range(args.steps)]
        step = make_step(vae, optimizer, batches, bf16, memory_format)
        set_malloc(keep)
        step()  # warm-up: oneDNN picks and caches its kernels on the first calls
        runs[(precision, batch)] = (step, batch * args.steps, keep, [])
    previous = keep
    for _ in range(args.repeats):
        for key, (step, count, keep, times) in runs.items():
            if keep != previous:
                set_malloc(keep)
                step()  # one untimed pass after a change of the malloc settings
                previous = keep
            start, cpu = time.perf_counter(), time.process_time()
            step()
            times.append((count / (time.perf_counter() - start), count / (time.process_time() - cpu)))

    base = [statistics.median(t[i] for t in runs[BASELINE][3]) for i in (0, 1)]
    print(f"VAE training step, {args.threads} thread(s), {args.repeats} interleaved repeats of {args.steps} steps; "
          f"median images per second of wall-clock time (min-max) and per second of this process's CPU time, "
          f"each with its ratio to {BASELINE[0]} at batch {BASELINE[1]}")
    for (precision, batch), (*_, times) in runs.items():
        wall, cpu = ([t[i] for t in times] for i in (0, 1))
        print(f"  {precision:30s} batch {batch:4d}: {statistics.median(wall):6.0f} img/s ({min(wall):.0f}-{max(wall):.0f}) "
              f"x{statistics.median(wall) / base[0]:.2f}  |  {statistics.median(cpu):6.0f} img/CPU-s "
              f"x{statistics.median(cpu) / base[1]:.2f}")
    at_default = [(precision, statistics.median(t[1] for t in times) / base[1])
                  for (precision, batch), (*_, times) in runs.items() if batch == BASELINE[1]]
    run.headline(f"VAE training step at batch {BASELINE[1]}, images per CPU second against {BASELINE[0]}: "
                 + ", ".join(f"{precision} x{ratio:.2f}" for precision, ratio in at_default))


def compare_gradients(args, run: record.Run, batch: int = 128) -> None:
    from drlurban.vae.model import load_weights, loss_terms
    from drlurban.vae.training import as_float_batch

    x = as_float_batch(torch.as_tensor(images(args, batch)))
    results = {}
    for name, bf16 in (("fp32", False), ("bf16", True)):
        vae = load_weights(args.gradients).train()
        torch.manual_seed(args.seed)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            logits, mu, log_var = vae(x)
        terms = loss_terms(logits.float(), x, mu.float(), log_var.float())
        terms["loss"].backward()
        results[name] = ({k: v.item() for k, v in terms.items()},
                         {n: p.grad.flatten() for n, p in vae.named_parameters()})
    (loss32, g32), (loss16, g16) = results["fp32"], results["bf16"]
    a, b = torch.cat(list(g32.values())), torch.cat(list(g16.values()))
    cosines = {n: torch.nn.functional.cosine_similarity(g32[n], g16[n], dim=0).item() for n in g32}
    worst = min(cosines, key=cosines.get)
    print(f"one step on {batch} bird-views of {args.data} with the weights {args.gradients}:")
    for key in ("loss", "kl", "nll"):
        print(f"  {key:4s} fp32 {loss32[key]:10.2f}  bf16 {loss16[key]:10.2f}  "
              f"relative difference {abs(loss16[key] - loss32[key]) / abs(loss32[key]):.2e}")
    cosine = torch.nn.functional.cosine_similarity(a, b, dim=0).item()
    print(f"  gradient cosine, all weights: {cosine:.5f}; "
          f"lowest per tensor: {cosines[worst]:.5f} ({worst}); norm bf16 / fp32: {b.norm().item() / a.norm().item():.4f}")
    run.headline(f"one bf16 step against the float32 one on {batch} real bird-views: loss relative difference "
                 f"{abs(loss16['loss'] - loss32['loss']) / abs(loss32['loss']):.1e}, gradient cosine {cosine:.5f} "
                 f"(lowest per weight tensor {cosines[worst]:.5f})")


if __name__ == "__main__":
    main()
