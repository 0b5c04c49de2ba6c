"""`python -m drlurban collect-birdview` and `python -m drlurban train-vae`."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from drlurban.sim.checks import finite_non_negative_float, finite_positive_float, non_negative_int, positive_int


def add_parsers(commands) -> None:
    p = commands.add_parser("collect-birdview", help="drive a noisy scripted car and save bird-views for the VAE")
    p.add_argument("--n", type=positive_int, default=50_000, help="number of images (default 50000, the paper's)")
    p.add_argument("--out", type=Path, required=True, help="dataset folder to create")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--scenarios", default="dense,empty", help="comma-separated, used in turn (default dense,empty)")
    p.add_argument("--noise", type=finite_non_negative_float, default=0.3, help="std of the driver's action noise (default 0.3)")
    p.add_argument("--birdview", type=json_object, default=None, metavar="JSON",
                   help='bird-view settings as JSON, e.g. \'{"velocity_horizon": 1.0}\' (default: the paper\'s)')
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset in --out")
    p.set_defaults(func=_collect)

    p = commands.add_parser("train-vae", help="pretrain the VAE on a bird-view dataset")
    p.add_argument("--data", type=Path, required=True, help="dataset folder (from collect-birdview)")
    p.add_argument("--out", type=Path, required=True, help="run folder (log.csv, checkpoint.pt, vae.pt)")
    p.add_argument("--epochs", type=positive_int, default=100, help="default 100, the paper's")
    p.add_argument("--batch-size", type=positive_int, default=128)
    p.add_argument("--lr", type=finite_positive_float, default=1e-4, help="Adam's learning rate (default 1e-4, the paper's)")
    p.add_argument("--max-images", type=positive_int, default=None, help="use only the first N images")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast for the forward pass (weights, optimiser and loss stay float32)")
    p.add_argument("--channels-last", action="store_true", help="NHWC memory layout for the model and the batches")
    p.add_argument("--threads", type=positive_int, default=None, help="torch threads for this run (default: torch's own)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.set_defaults(func=_train)


def json_object(text: str) -> dict:
    """An argparse type: a JSON object ({"velocity_horizon": 1.0})."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"must be a JSON object such as '{{\"velocity_horizon\": 1.0}}', got {text!r} ({error})")
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object such as '{{\"velocity_horizon\": 1.0}}', got {text!r}")
    return value


def _command() -> str:
    return "python -m drlurban " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _collect(args) -> int:
    from drlurban.vae.dataset import collect

    scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())
    for name in scenarios or ("",):
        if name not in ("dense", "empty"):
            raise ValueError(f"--scenarios: unknown scenario {name!r} in {args.scenarios!r}; accepted: 'dense', 'empty', comma-separated")
    try:
        meta = collect(
            args.out,
            n=args.n,
            seed=args.seed,
            scenarios=scenarios,
            noise=args.noise,
            birdview=args.birdview,
            overwrite=args.overwrite,
            command=_command(),
        )
    except (FileExistsError, ValueError) as error:
        raise SystemExit(str(error)) from error
    print(json.dumps({k: meta[k] for k in ("images", "episodes", "terminations", "seconds")}))
    return 0


def _train(args) -> int:
    from drlurban.vae.training import cpu_computes_bf16, train

    if args.bf16 and args.device == "cpu" and not cpu_computes_bf16():
        print("note: --bf16 on a CPU without bfloat16 arithmetic (neither AVX512-BF16 nor AMX): the autocast is "
              "emulated and likely slower than float32 here; `python benchmarks/vae_speed.py` measures both",
              file=sys.stderr)
    try:
        meta = train(
            args.data,
            args.out,
            epochs=args.epochs,
            batch_size=args.batch_size,
            lr=args.lr,
            seed=args.seed,
            device=args.device,
            max_images=args.max_images,
            bf16=args.bf16,
            channels_last=args.channels_last,
            threads=args.threads,
            resume=args.resume,
            command=_command(),
        )
    except (FileExistsError, FileNotFoundError, ValueError) as error:
        raise SystemExit(str(error)) from error
    print(json.dumps({"final": meta["final"], "held_out_iou": meta["held_out_iou"]}, indent=2))
    return 0
