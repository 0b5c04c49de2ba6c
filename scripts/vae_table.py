"""Write the table of the shipped VAEs on the held-out drives into data/vae/README.md.

    python scripts/vae_table.py

(and the per-layer IoU of the CPU-budget VAEs on the images held out of their training sets
into data/vae/README.md and data/vae-velocity/README.md, from their `vae.json`).

Reads each shipped VAE's `vae.json` (data/vae, data/vae-paper, data/vae-velocity,
data/vae-velocity-paper; those present) and its `held_out_drives` report, which
`scripts/ship_vae.py --held-out` or `scripts/evaluate_vae.py --record` wrote, and replaces the
text between the README's two table markers with one column a VAE: its budget, every measure
of `drlurban.vae.metrics.report_table` and the goals, the seconds its training set and its
held-out drives took to collect (as their manifests recorded them, copied into `vae.json`), and
its training time from its `log.csv` (`epoch_seconds`). The figures are the files', unrounded beyond the table's digits,
so the README says what the files say.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from drlurban.experiments.marked_text import rewrite_between  # noqa: E402
from drlurban.vae.metrics import report_table  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
VAES = ("vae", "vae-paper", "vae-velocity", "vae-velocity-paper")
README = ROOT / "data" / "vae" / "README.md"
START, END = "<!-- held-out table: written by scripts/vae_table.py -->", "<!-- end of the held-out table -->"


def epoch_seconds(log: Path) -> np.ndarray:
    """Each epoch's wall-clock seconds, from a run's log.csv: its `seconds` column counts from the
    start of the command that trained the epoch, so a resume shows as the count falling (an epoch
    right after a resume that took longer than the whole command before it would read as a
    continuation; none of the shipped logs has one)."""
    seconds = pd.read_csv(log)["seconds"].to_numpy(float)
    before = np.concatenate([[0.0], seconds[:-1]])
    return np.where(seconds > before, seconds - before, seconds)


def training_time(log: Path) -> tuple[str, str]:
    """The table's two training rows for one VAE: the epochs' sum, and its epochs' times."""
    epochs = epoch_seconds(log)
    total = epochs.sum()
    whole = f"{total / 3600:.1f} h" if total >= 3600 else f"{total / 60:.0f} min"
    rest = f"; the slowest of the rest {epochs[1:].max():.0f} s" if len(epochs) > 1 else ""
    return whole, f"median {np.median(epochs):.0f} s; the first {epochs[0]:.0f} s{rest}"


def markdown() -> str:
    meta = {f"data/{name}": json.loads((ROOT / "data" / name / "vae.json").read_text())
            for name in VAES if (ROOT / "data" / name / "vae.json").is_file()}
    missing = [name for name, m in meta.items() if "held_out_drives" not in m]
    if missing:
        raise SystemExit(f"{missing} record no held_out_drives; scripts/evaluate_vae.py --record writes them")
    table = report_table({name: m["held_out_drives"] for name, m in meta.items()})
    names = list(meta)
    lines = ["| measure | " + " | ".join(names) + " | goal |", "|---" * (len(names) + 2) + "|",
             "| budget | " + " | ".join(f"{m['epochs']} epochs, lr {m['lr']:g}, batch {m['batch_size']}"
                                      for m in meta.values()) + " | |",
             "| held-out drives | " + " | ".join(f"{m['held_out_drives']['images']} images, seed "
                                               f"{m['held_out_drives']['dataset']['seed']}" for m in meta.values()) + " | |"]
    lines.append("| collecting the bird-views (`collect-birdview`, as the dataset recorded it) | "
                 + " | ".join(f"training set {m['dataset']['seconds']:.0f} s; held-out drives "
                              f"{m['held_out_drives']['dataset']['seconds']:.0f} s" for m in meta.values()) + " | |")
    lines.append("| loss of the images held out of its training set, after its last epoch (`vae.json`'s `final` "
                 "`val_loss`, from log.csv) | " + " | ".join(f"{m['final']['val_loss']:.1f} ({spaced(m['held_out'])} images, "
                                                          f"epoch {m['final']['epoch']:.0f})" for m in meta.values()) + " | |")
    times = {name: training_time(ROOT / name / "log.csv") for name in names}
    lines += ["| training wall-clock (the sum of the epochs' times in log.csv) | "
              + " | ".join(times[n][0] for n in names) + " | |",
              "| an epoch | " + " | ".join(times[n][1] for n in names) + " | |"]
    lines += [f"| {measure} | " + " | ".join(row[n] for n in names) + f" | {row['goal']} |"
              for measure, row in table.iterrows()]
    met = {name: [g for g, ok in m["held_out_drives"]["goals_met"].items() if ok] for name, m in meta.items()}
    lines.append("| goals met | " + " | ".join(", ".join(v) or "none" for v in met.values()) + " | |")
    return "\n".join(lines)


#: The images held out of each training set: the per-layer IoU tables of data/vae/README.md and
#: data/vae-velocity/README.md, written from `vae.json`'s `held_out_iou` and `shipped_sample_iou`.
SPLIT_START, SPLIT_END = "<!-- split table: written by scripts/vae_table.py -->", "<!-- end of the split table -->"
LAYERS = ("road", "route", "others", "ego")


def spaced(n: int) -> str:
    """A count as the READMEs' prose writes it: 2 500."""
    return f"{n:,}".replace(",", " ")


def sample_size(name: str) -> int:
    """The images of data/<name>/held_out_sample.npz."""
    with np.load(ROOT / "data" / name / "held_out_sample.npz") as sample:
        return len(sample[sample.files[0]])


def split_table(name: str) -> str:
    """The IoU per layer between a CPU-budget VAE's held-out images and their reconstructions:
    data/vae's against its goals, data/vae-velocity's beside data/vae's (on history-only pictures)."""
    meta = {v: json.loads((ROOT / "data" / v / "vae.json").read_text()) for v in ("vae", name)}
    own = meta[name]
    labels = {"road": "road", "route": "route", "others": "other vehicles, newest frame", "ego": "ego"}
    if name == "vae":
        lines = [f"| layer | IoU ({spaced(own['held_out'])} held-out images) | IoU (the shipped "
                 f"{spaced(sample_size(name))}-image sample) | goal |",
                 "|---|---|---|---|"]
        lines += [f"| {labels[k]} | {own['held_out_iou'][k]:.3f} | {own['shipped_sample_iou'][k]:.3f} | "
                  f"{own['iou_goals'][k]:g} |" for k in LAYERS]
        short = [f"{labels[k]} ({own['held_out_iou'][k]:.3f} against {own['iou_goals'][k]:g})" for k in LAYERS
                 if own["held_out_iou"][k] < own["iou_goals"][k]]
        met = [labels[k] for k in LAYERS if own["held_out_iou"][k] >= own["iou_goals"][k]]
        lines += ["", f"On the {spaced(own['held_out'])} held-out images, goals met: {'; '.join(met) or 'none'}. "
                      f"Short of its goal: {'; '.join(short) or 'none'}."]
        return "\n".join(lines)
    labels.update(others="other vehicles, newest frame (stretched boxes)", ego="ego (stretched box)")
    shipped = meta["vae"]
    lines = [f"| layer | this VAE ({spaced(own['held_out'])} held-out) | this VAE (the shipped "
             f"{spaced(sample_size(name))}-image sample) | shipped VAE, history-only pictures "
             f"({spaced(shipped['held_out'])}) |", "|---|---|---|---|"]
    lines += [f"| {labels[k]} | {own['held_out_iou'][k]:.3f} | {own['shipped_sample_iou'][k]:.3f} | "
              f"{shipped['held_out_iou'][k]:.3f} |" for k in LAYERS]
    return "\n".join(lines)


def main() -> None:
    rewrite_between(README, START, END, "\n" + markdown() + "\n")
    print(f"wrote the held-out table into {README}")
    for name in ("vae", "vae-velocity"):
        readme = ROOT / "data" / name / "README.md"
        rewrite_between(readme, SPLIT_START, SPLIT_END, "\n" + split_table(name) + "\n")
        print(f"wrote the held-out images' IoU into {readme}")


if __name__ == "__main__":
    import argparse

    # No options: --help prints what the script writes, instead of writing it.
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    main()
