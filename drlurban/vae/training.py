"""Pretraining the VAE: `python -m drlurban train-vae` (paper: Adam, lr 1e-4, 100 epochs).

A run folder holds `log.csv` (one row per epoch), `checkpoint.pt` (written after every
epoch: weights, optimiser, epoch, random states; an interrupted run resumes from it with
`resume=True`), and at the end `vae.pt` (a plain state_dict) with `vae.json` (command,
seed, budget, final losses and the per-layer reconstruction IoU on held-out images).

The checkpoint holds tensors and plain data only (the state_dicts, the random states as
uint8 tensors, the epoch and the settings), and is read back with
`torch.load(..., weights_only=True)`: a file that carries any other pickled object is
refused (`ValueError`) before that object is built.

Speed (`python benchmarks/vae_speed.py` measures it, in images per second against the fp32 path
in the same run; data/vae/README.md gives the epoch times of the paper-budget runs):
- `bf16=True`: the forward pass under `torch.autocast(<device type>, torch.bfloat16)`, so
  that the convolutions run in bfloat16 (AMX on recent x86 CPUs, tensor cores on GPUs);
  the weights, the optimiser and the loss (computed on the logits cast back to float32)
  stay in float32. The held-out loss and the reconstructions are always computed in float32.
- `channels_last=True`: the model and the batches in NHWC layout, oneDNN's native one.
  The images are kept as uint8 N x H x W x 3 (a quarter of the memory of float32) and each
  batch is converted on the fly; its NCHW view of NHWC memory is already channels-last.
- On the CPU, glibc's malloc is told to keep freed memory (`keep_freed_memory`): by default
  it hands every large activation back to the system and the next step takes page faults
  to get it again (about a tenth of a step's time on this machine).
- `threads`: torch's intra-op threads for this run (`torch.set_num_threads`; restored on
  return); two runs side by side on one thread each use two cores best.
"""

from __future__ import annotations

import csv
import ctypes
import pickle
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from drlurban.vae import dataset as birdview_dataset
from drlurban.vae.model import OBJECT_WEIGHT, VAE, loss_terms, save_weights
from drlurban.vae import metrics
from drlurban.vae.metrics import layer_iou

LOG_FIELDS = ("epoch", "train_loss", "train_kl", "train_nll", "val_loss", "val_kl", "val_nll", "seconds")
CHECKPOINT = "checkpoint.pt"
#: Settings a resumed run must share with the run that wrote the checkpoint.
RESUME_SETTINGS = ("batch_size", "lr", "seed", "object_weight", "val_fraction", "max_images", "bf16")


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
    bf16: bool = False,
    channels_last: bool = False,
    threads: int | None = None,
    resume: bool = False,
    progress: bool = True,
    command: str | None = None,
) -> dict:
    """Train (or resume) a VAE on a bird-view dataset; returns the final metadata."""
    if threads is not None and threads < 1:
        raise ValueError(f"threads must be a positive number, got {threads}")
    if torch.device(device).type == "cpu":
        keep_freed_memory()
    with _threads(threads):
        return _train(data, run_dir, epochs, batch_size, lr, seed, device, max_images, val_fraction, object_weight,
                      bf16, channels_last, resume, progress, command)


def _train(data, run_dir, epochs, batch_size, lr, seed, device, max_images, val_fraction, object_weight,
           bf16, channels_last, resume, progress, command) -> dict:
    run_dir = Path(run_dir)
    checkpoint_path = run_dir / CHECKPOINT
    settings = {"batch_size": batch_size, "lr": lr, "seed": seed, "object_weight": object_weight,
                "val_fraction": val_fraction, "max_images": max_images, "bf16": bf16}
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
    memory_format = torch.channels_last if channels_last else torch.contiguous_format
    x_train = torch.as_tensor(train_images).to(device)  # uint8 N x H x W x 3
    x_val = torch.as_tensor(val_images).to(device)
    device_type = torch.device(device).type

    torch.manual_seed(seed)
    vae = VAE().to(device, memory_format=memory_format)
    optimizer = torch.optim.Adam(vae.parameters(), lr=lr)
    generator = torch.Generator(device="cpu").manual_seed(seed)
    first_epoch = 0
    if resume:
        state = read_checkpoint(checkpoint_path)
        saved = state.get("settings", {})
        changed = {k: (saved[k], settings[k]) for k in RESUME_SETTINGS if k in saved and saved[k] != settings[k]}
        if changed:
            raise ValueError(f"{checkpoint_path} was written with other settings (saved, asked): {changed}; "
                             "resume with the same settings or start a new run folder")
        vae.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        if "cuda_rng" in state and device_type == "cuda":
            torch.cuda.set_rng_state(state["cuda_rng"], torch.device(device))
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
            terms = train_step(vae, optimizer, x, object_weight, bf16, memory_format)
            for key in sums:
                sums[key] += terms[key].item() * len(x)
            bar.set_postfix(loss=f"{terms['loss'].item():.0f}", refresh=False)
        train_means = {k: v / len(x_train) for k, v in sums.items()}
        val_means = evaluate_loss(vae, x_val, batch_size, object_weight, memory_format)
        row = [epoch + 1, *(round(train_means[k], 3) for k in ("loss", "kl", "nll"))]
        row += [round(val_means[k], 3) for k in ("loss", "kl", "nll")]
        row.append(round(time.time() - start, 1))
        with log_path.open("a", newline="") as f:
            csv.writer(f).writerow(row)
        state = {
            "model": vae.state_dict(),
            "optimizer": optimizer.state_dict(),
            "generator": generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "epoch": epoch + 1,
            "settings": settings,
        }
        if device_type == "cuda":
            state["cuda_rng"] = torch.cuda.get_rng_state(torch.device(device))
        torch.save(state, checkpoint_path.with_suffix(".tmp"))
        checkpoint_path.with_suffix(".tmp").replace(checkpoint_path)  # never a half-written checkpoint
        if progress:
            tqdm.write(f"epoch {epoch + 1}: train loss {train_means['loss']:.1f}, held-out loss {val_means['loss']:.1f}")

    vae.eval()
    iou = layer_iou(val_images, vae.cpu().to(memory_format=torch.contiguous_format).reconstruct(val_images))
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
        "bf16": bf16,
        "channels_last": channels_last,
        "threads": torch.get_num_threads(),
        "final": dict(zip(LOG_FIELDS, _last_row(log_path))),
        "held_out_iou": iou,
    }
    save_weights(vae, run_dir / "vae.pt", meta)
    return meta


def read_checkpoint(path: Path) -> dict:
    """A training checkpoint, read with weights_only=True (tensors and plain data only)."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        raise ValueError(f"{path} holds more than tensors and plain data, and is refused "
                         f"(read with weights_only=True): {error}") from error
    except Exception as error:
        raise ValueError(f"{path} is not a readable checkpoint ({error})") from error
    missing = [k for k in ("model", "optimizer", "generator", "torch_rng", "epoch") if k not in state] \
        if isinstance(state, dict) else ["all keys"]
    if missing:
        raise ValueError(f"{path} is not a train-vae checkpoint (missing {missing})")
    return state


def train_step(vae: VAE, optimizer, images: torch.Tensor, object_weight: float = OBJECT_WEIGHT,
               bf16: bool = False, memory_format=torch.contiguous_format) -> dict[str, torch.Tensor]:
    """One Adam step on a batch of uint8 images (N, H, W, 3); returns the loss terms."""
    x = as_float_batch(images, memory_format)
    with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=bf16):
        logits, mu, log_var = vae(x)
    terms = loss_terms(logits.float(), x, mu.float(), log_var.float(), object_weight)
    optimizer.zero_grad(set_to_none=True)
    terms["loss"].backward()
    optimizer.step()
    return terms


def as_float_batch(images: torch.Tensor, memory_format=torch.contiguous_format) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> float (N, 3, H, W) in [0, 1], in `memory_format`."""
    return images.permute(0, 3, 1, 2).float().div_(255.0).contiguous(memory_format=memory_format)


def cpu_computes_bf16() -> bool:
    """Whether this CPU has bfloat16 arithmetic (AVX512-BF16 or AMX), on which oneDNN runs bf16
    convolutions natively; without it bf16 autocast is emulated and usually slower than float32
    (`python benchmarks/vae_speed.py` measures both)."""
    probes = [getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
    return any(probe() for probe in probes if probe is not None)


def keep_freed_memory() -> bool:
    """Ask glibc's malloc to keep freed blocks for reuse (process-wide; False where not glibc).

    M_MMAP_THRESHOLD (-3) = 1 GiB: large blocks come from the heap rather than from fresh
    mmaps; M_TRIM_THRESHOLD (-1) = 1 GiB: freed heap memory is not handed back at once.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(-3, 1 << 30)) and bool(libc.mallopt(-1, 1 << 30))
    except (OSError, AttributeError):
        return False


@contextmanager
def _threads(threads: int | None):
    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@torch.no_grad()
def evaluate_loss(vae: VAE, x: torch.Tensor, batch_size: int, object_weight: float,
                  memory_format=torch.contiguous_format) -> dict:
    """Mean loss terms (float32, the mean latent) over uint8 images (N, H, W, 3)."""
    vae.eval()
    sums = {"loss": 0.0, "kl": 0.0, "nll": 0.0}
    for i in range(0, len(x), batch_size):
        batch = as_float_batch(x[i : i + batch_size], memory_format)
        logits, mu, log_var = vae(batch, sample=False)
        terms = loss_terms(logits, batch, mu, log_var, object_weight)
        for key in sums:
            sums[key] += terms[key].item() * len(batch)
    return {k: v / len(x) for k, v in sums.items()}


def _last_row(log_path: Path) -> list:
    with log_path.open() as f:
        rows = list(csv.reader(f))
    return [float(v) for v in rows[-1]]


def held_out_report(vae: VAE, images: np.ndarray, batch_size: int = 250, object_weight: float = OBJECT_WEIGHT) -> dict:
    """A trained VAE judged on uint8 images (N, 64, 64, 3) it never saw: the loss terms
    (float32, from the mean latent) and `drlurban.vae.metrics.report` on its mean
    reconstructions, computed batch by batch on the CPU."""
    vae = vae.cpu().to(memory_format=torch.contiguous_format).eval()
    reconstructions = np.concatenate([vae.reconstruct(images[i : i + batch_size])
                                      for i in range(0, len(images), batch_size)])
    loss = evaluate_loss(vae, torch.as_tensor(images), batch_size, object_weight)
    return {"loss": loss, **metrics.report(images, reconstructions)}
