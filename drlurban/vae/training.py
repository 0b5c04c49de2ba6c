"""Pretraining the VAE: `python -m drlurban train-vae` (paper: Adam, lr 1e-4, 100 epochs).

A run folder holds `log.csv` (one row per epoch), `checkpoint.pt` (written after every
epoch: weights, optimiser, epoch, random states; an interrupted run resumes from it with
`resume=True`), and at the end `vae.pt` (a plain state_dict) with `vae.json` (command,
seed, budget, final losses and the per-layer reconstruction IoU on held-out images).
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from drlurban.vae import dataset as birdview_dataset
from drlurban.vae.model import OBJECT_WEIGHT, VAE, loss_terms, save_weights, to_tensor
from drlurban.vae.metrics import layer_iou

LOG_FIELDS = ("epoch", "train_loss", "train_kl", "train_nll", "val_loss", "val_kl", "val_nll", "seconds")


def train(
    data: Path,
    run_dir: Path,
    epochs: int = 100,
    batch_size: int = 128,
    lr: float = 1e-4,
    seed: int = 0,
    device: str = "cpu",
    max_images: int | None = None,
    val_fraction: float = 0.05,
    object_weight: float = OBJECT_WEIGHT,
    resume: bool = False,
    progress: bool = True,
    command: str | None = None,
) -> dict:
    """Train (or resume) a VAE on a bird-view dataset; returns the final metadata."""
    run_dir = Path(run_dir)
    checkpoint_path = run_dir / "checkpoint.pt"
    if run_dir.exists() and any(run_dir.iterdir()) and not resume:
        raise FileExistsError(f"{run_dir} already holds a run; pass resume=True (--resume) to continue it")
    if resume and not checkpoint_path.is_file():
        raise FileNotFoundError(f"nothing to resume: no {checkpoint_path}")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} asked for, but torch sees no GPU; use --device cpu")
    run_dir.mkdir(parents=True, exist_ok=True)

    images = birdview_dataset.load(data, max_images)
    order = np.random.default_rng(seed).permutation(len(images))
    n_val = max(1, int(round(val_fraction * len(images))))
    val_images, train_images = images[order[:n_val]], images[order[n_val:]]
    x_train = to_tensor(train_images, device)
    x_val = to_tensor(val_images, device)

    torch.manual_seed(seed)
    vae = VAE().to(device)
    optimizer = torch.optim.Adam(vae.parameters(), lr=lr)
    generator = torch.Generator(device="cpu").manual_seed(seed)
    first_epoch = 0
    if resume:
        state = torch.load(checkpoint_path, map_location=device, weights_only=False)
        vae.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        first_epoch = state["epoch"]
    log_path = run_dir / "log.csv"
    if not log_path.exists():
        with log_path.open("w", newline="") as f:
            csv.writer(f).writerow(LOG_FIELDS)

    start = time.time()
    for epoch in range(first_epoch, epochs):
        vae.train()
        permutation = torch.randperm(len(x_train), generator=generator)
        sums = {"loss": 0.0, "kl": 0.0, "nll": 0.0}
        batches = range(0, len(x_train), batch_size)
        bar = tqdm(batches, desc=f"epoch {epoch + 1}/{epochs}", leave=False, disable=not progress)
        for i in bar:
            x = x_train[permutation[i : i + batch_size].to(device)]
            logits, mu, log_var = vae(x)
            terms = loss_terms(logits, x, mu, log_var, object_weight)
            optimizer.zero_grad(set_to_none=True)
            terms["loss"].backward()
            optimizer.step()
            for key in sums:
                sums[key] += terms[key].item() * len(x)
            bar.set_postfix(loss=f"{terms['loss'].item():.0f}", refresh=False)
        train_means = {k: v / len(x_train) for k, v in sums.items()}
        val_means = evaluate_loss(vae, x_val, batch_size, object_weight)
        row = [epoch + 1, *(round(train_means[k], 3) for k in ("loss", "kl", "nll"))]
        row += [round(val_means[k], 3) for k in ("loss", "kl", "nll")]
        row.append(round(time.time() - start, 1))
        with log_path.open("a", newline="") as f:
            csv.writer(f).writerow(row)
        torch.save(
            {
                "model": vae.state_dict(),
                "optimizer": optimizer.state_dict(),
                "generator": generator.get_state(),
                "torch_rng": torch.get_rng_state(),
                "epoch": epoch + 1,
            },
            checkpoint_path,
        )
        if progress:
            tqdm.write(f"epoch {epoch + 1}: train loss {train_means['loss']:.1f}, held-out loss {val_means['loss']:.1f}")

    vae.eval()
    iou = layer_iou(val_images, vae.cpu().reconstruct(val_images))
    meta = {
        "command": command,
        "data": str(data),
        "images": int(len(images)),
        "held_out": int(n_val),
        "epochs": epochs,
        "batch_size": batch_size,
        "lr": lr,
        "seed": seed,
        "object_weight": object_weight,
        "device": device,
        "final": dict(zip(LOG_FIELDS, _last_row(log_path))),
        "held_out_iou": iou,
    }
    save_weights(vae, run_dir / "vae.pt", meta)
    return meta


@torch.no_grad()
def evaluate_loss(vae: VAE, x: torch.Tensor, batch_size: int, object_weight: float) -> dict:
    vae.eval()
    sums = {"loss": 0.0, "kl": 0.0, "nll": 0.0}
    for i in range(0, len(x), batch_size):
        batch = x[i : i + batch_size]
        logits, mu, log_var = vae(batch, sample=False)
        terms = loss_terms(logits, batch, mu, log_var, object_weight)
        for key in sums:
            sums[key] += terms[key].item() * len(batch)
    return {k: v / len(x) for k, v in sums.items()}


def _last_row(log_path: Path) -> list:
    with log_path.open() as f:
        rows = list(csv.reader(f))
    return [float(v) for v in rows[-1]]
