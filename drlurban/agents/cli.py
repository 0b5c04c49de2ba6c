"""Command-line parsers for `python -m drlurban train` and `python -m drlurban evaluate`.

    python -m drlurban train --algo sac --scenario dense --steps 100000 --seed 0
    python -m drlurban train --algo ddqn --scenario empty --set exploration=uniform
    python -m drlurban train --algo ddqn --env "discrete_steering=(-0.3,-0.15,0,0.15,0.3)"
    python -m drlurban evaluate runs/sac-dense-s0 --episodes 50 --csv results.csv

The env is `gymnasium.make("drlurban/Roundabout-v0", scenario=..., action_type=...,
observation=...)`; DDQN gets discrete actions, the others continuous ones. The paper's agents
observe the 64-d latent state by default, the DDPG baseline the front-view image. `--env`
overrides a setting of the task (drlurban.task.env.default_config; a dotted key reaches into a
nested one, e.g. `--env reward.speed_limit=None`); the run's config.json records it and
`evaluate` uses it.
"""

from __future__ import annotations

import argparse
import ast
import json
from pathlib import Path

from drlurban.sim.checks import non_negative_int, positive_int
from drlurban.task.vocabulary import ALGORITHMS, ENV_ID, SCENARIOS, TEST_SEED_OFFSET, env_kwargs_for


def parse_overrides(pairs: list[str]) -> dict:
    """["exploration=uniform", "alpha=0.1", "delta=(0.3,0.1)"] -> a dict of Python values."""
    out = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"--set expects key=value, got {pair!r}")
        try:
            out[key.strip()] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key.strip()] = value  # a bare string such as uniform
    return out


def parse_env_overrides(pairs: list[str]) -> dict:
    """["frame_skip=1", "reward.speed_limit=None"] -> {"frame_skip": 1, "reward": {"speed_limit": None}}
    (checked by the env, which names an unknown key and the accepted ones)."""
    out: dict = {}
    for key, value in parse_overrides(pairs).items():
        *parents, leaf = key.split(".")
        node = out
        for name in parents:
            node = node.setdefault(name, {})
            if not isinstance(node, dict):
                raise argparse.ArgumentTypeError(f"--env sets {name!r} and a key inside it")
        node[leaf] = value
    return out


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("train", help="train an agent on the roundabout task")
    p.add_argument("--algo", choices=ALGORITHMS, required=True)
    p.add_argument("--scenario", choices=SCENARIOS, default=None, help="default: dense (with --resume: the run's)")
    p.add_argument("--observation", choices=("latent", "kinematic", "front"), default=None,
                   help="default: latent (front for ddpg)")
    p.add_argument("--steps", type=positive_int, default=None,
                   help=f"env steps in total (default {TRAIN_DEFAULTS['steps']}; with --resume: the run's)")
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help=f"default {TRAIN_DEFAULTS['seed']} (with --resume: the run's)")
    p.add_argument("--run-dir", default=None, help="default: runs/<algo>-<scenario>-s<seed>")
    p.add_argument("--eval-every", type=positive_int, default=None,
                   help=f"env steps between evaluations (default {TRAIN_DEFAULTS['eval_every']}; with --resume: the run's)")
    p.add_argument("--eval-steps", type=positive_int, default=None,
                   help=f"env steps of whole episodes, at least, per evaluation (default {TRAIN_DEFAULTS['eval_steps']}; "
                        "with --resume: the run's)")
    p.add_argument("--checkpoint-every", type=positive_int, default=None, help="default: --eval-every (with --resume: the run's)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override an agent config field (repeatable), e.g. --set exploration=uniform")
    p.add_argument("--env", dest="env_overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a task setting (repeatable; dotted keys for nested ones), e.g. --env frame_skip=1")
    p.add_argument("--no-save-buffer", action="store_true", help="do not save the replay buffer with checkpoints")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="continue the run in --run-dir")
    mode.add_argument("--overwrite", action="store_true", help="delete an existing --run-dir first")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (default: torch's choice)")
    p.set_defaults(func=run_train)
    return p


TRAIN_DEFAULTS = {"eval_every": 5000, "eval_steps": 1000, "steps": 100_000, "seed": 0}


def _train_settings(args: argparse.Namespace, run_dir: Path) -> dict:
    """The env, the budget, the seed and the evaluation settings of `train`: from the flags, with their defaults for
    a new run; with --resume, the run's own (config.json) wherever no flag was given, so that
    `--resume` alone continues the run as it was started (a flag that differs from the run's
    is refused by the loop, naming the setting)."""
    recorded = {}
    if args.resume and (run_dir / "config.json").is_file():
        recorded = json.loads((run_dir / "config.json").read_text())
    if recorded and args.scenario is None and args.observation is None and not args.env_overrides:
        env_kwargs = recorded["env_kwargs"]
    else:
        env_kwargs = env_kwargs_for(args.algo, args.scenario or "dense", args.observation)
        env_config = parse_env_overrides(args.env_overrides)
        if env_config:
            env_kwargs["config"] = env_config
    settings = {"env_kwargs": env_kwargs}
    for name in ("eval_every", "eval_steps", "steps", "seed"):
        given = getattr(args, name)
        settings[name] = given if given is not None else recorded.get(name, TRAIN_DEFAULTS[name])
    settings["checkpoint_every"] = (args.checkpoint_every if args.checkpoint_every is not None
                                    else recorded.get("checkpoint_every"))
    settings["save_buffer"] = recorded.get("save_buffer", True) if recorded and not args.no_save_buffer else not args.no_save_buffer
    return settings


def run_train(args: argparse.Namespace) -> Path:
    from drlurban.agents.loop import train

    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)
    seed = args.seed if args.seed is not None else TRAIN_DEFAULTS["seed"]
    run_dir = args.run_dir or f"runs/{args.algo}-{args.scenario or 'dense'}-s{seed}"
    overrides = parse_overrides(args.overrides)
    settings = _train_settings(args, Path(run_dir))
    run = train(
        args.algo, ENV_ID, run_dir=run_dir, config=overrides or None, **settings,
        resume=args.resume, overwrite=args.overwrite, progress=not args.no_progress, device=args.device,
    )
    print(f"run saved in {run}")
    return run


def add_evaluate_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("evaluate", help="evaluate a trained agent")
    p.add_argument("agent", help="a run directory or a model.pt")
    p.add_argument("--scenario", choices=SCENARIOS, default=None, help="default: the run's")
    p.add_argument("--observation", choices=("latent", "kinematic", "front"), default=None, help="default: the run's")
    p.add_argument("--episodes", type=positive_int, default=50, help="default 50")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help=f"base seed of the test stream (default 0; the reproduction scores a run of seed s from "
                        f"{TEST_SEED_OFFSET} + s)")
    p.add_argument("--csv", default=None, help="write one row an episode here")
    p.add_argument("--json", default=None, help="write the summary here")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.set_defaults(func=run_evaluate)
    return p


def run_evaluate(args: argparse.Namespace) -> dict:
    from drlurban.agents.algorithms import load
    from drlurban.agents.envs import recorded_env_kwargs
    from drlurban.agents.evaluation import evaluate

    agent_path = Path(args.agent)
    if not agent_path.exists():
        raise FileNotFoundError(f"agent {args.agent!r}: no run directory or model.pt there")
    run_dir = agent_path if agent_path.is_dir() else agent_path.parent
    settings_path = run_dir / "config.json"
    # the recorded env, its VAE named (the run's agent reads only the latent it learned from)
    env_kwargs = recorded_env_kwargs(json.loads(settings_path.read_text())) if settings_path.exists() else {}
    if not env_kwargs:
        algo = load(agent_path).name
        env_kwargs = env_kwargs_for(algo, args.scenario or "dense", args.observation)
    if args.scenario:
        env_kwargs["scenario"] = args.scenario
    if args.observation:
        env_kwargs["observation"] = args.observation
    results = evaluate(agent_path, ENV_ID, episodes=args.episodes, seed=args.seed, env_kwargs=env_kwargs,
                       csv_path=args.csv, device=args.device)
    summary = {k: v for k, v in results.items() if k != "per_episode"}
    print(json.dumps(summary, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
    return results
