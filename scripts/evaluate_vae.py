"""Judge trained VAEs on bird-views from drives their training never saw, side by side.

    python scripts/evaluate_vae.py --held-out runs/birdview-heldout-5k runs/vae-a/vae.pt runs/vae-b/vae.pt
        [--max-images 5000] [--json out.json] [--record]

Each file is a VAE's weights (`vae.pt`) or a training run's `checkpoint.pt` (its model at
the last finished epoch, to follow a run under way). For each: the held-out loss (float32, the mean latent, vehicle pixels weighted
as in training), the pooled IoU per layer, the IoU of each history frame's boxes, and the
per-vehicle recall of the newest frame by distance band and on the route ahead within 20 m
(`drlurban.vae.metrics`), with the goals of `drlurban.vae.metrics.GOALS`. One thread: it can
run beside trainings.

With --record, each report is also written into the `vae.json` beside its `vae.pt` as
`held_out_drives` (with the held-out dataset's settings and this command), the key that
`scripts/ship_vae.py --held-out` writes, so that every shipped VAE carries its figures on the
same drives. A `vae.json` that has the key already is left alone unless --overwrite.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from drlurban.vae import dataset as birdview_dataset  # noqa: E402
from drlurban.vae.metrics import GOALS, report_table  # noqa: E402
from drlurban.vae.model import VAE, load_weights  # noqa: E402
from drlurban.vae.training import CHECKPOINT, held_out_report, read_checkpoint  # noqa: E402


def load(path: Path) -> VAE:
    """The weights of a `vae.pt`, or the model of a train-vae checkpoint (read weights_only)."""
    if path.name != CHECKPOINT:
        return load_weights(path)
    state = read_checkpoint(path)
    vae = VAE()
    vae.load_state_dict(state["model"])
    print(f"{path}: the model after epoch {state['epoch']}")
    return vae.eval()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("weights", nargs="+", type=Path)
    parser.add_argument("--held-out", type=Path, required=True, help="a bird-view dataset folder")
    parser.add_argument("--max-images", type=int, default=None)
    parser.add_argument("--json", type=Path, default=None, help="also write the reports here")
    parser.add_argument("--record", action="store_true", help="write each report into the vae.json beside its vae.pt")
    parser.add_argument("--overwrite", action="store_true", help="with --record: replace a recorded report")
    args = parser.parse_args()
    if args.record:
        for weights in args.weights:
            meta = weights.with_suffix(".json")
            if weights.name == CHECKPOINT or not meta.is_file():
                raise SystemExit(f"--record needs a vae.pt with its vae.json beside it; {weights} has none")
            if "held_out_drives" in json.loads(meta.read_text()) and not args.overwrite:
                raise SystemExit(f"{meta} already records held_out_drives; pass --overwrite to replace them")
    torch.set_num_threads(1)
    images = birdview_dataset.load(args.held_out, args.max_images)
    reports = {str(w): held_out_report(load(w), images) for w in args.weights}
    table = report_table(reports)
    print(f"{len(images)} held-out images from {args.held_out}; goals: {GOALS}")
    print("| measure | " + " | ".join(table.columns) + " |")
    print("|---|" + "---|" * len(table.columns))
    for measure, row in table.iterrows():
        print(f"| {measure} | " + " | ".join(row) + " |")
    if args.json:
        args.json.write_text(json.dumps(reports, indent=2) + "\n")
    if args.record:
        dataset = json.loads((args.held_out / birdview_dataset.META).read_text())
        command = "python scripts/evaluate_vae.py " + " ".join(sys.argv[1:])
        for weights in args.weights:
            meta_path = weights.with_suffix(".json")
            meta = json.loads(meta_path.read_text())
            meta["held_out_drives"] = {"dataset": dataset, "command": command, **reports[str(weights)]}
            meta_path.write_text(json.dumps(meta, indent=2) + "\n")
            print(f"recorded in {meta_path}")


if __name__ == "__main__":
    main()
