"""The reproduction: `python -m drlurban reproduce` and `python -m drlurban table`.

A sweep is a list of independent jobs (algorithm x scenario x seed), each a training run
followed by a 50-episode evaluation on seeds that no training or tuning run used (env seeds
derived from 10000 + the run's seed; training uses the run's seed). A runner executes
the jobs; the default runs them in a local process pool, one torch thread each. A job's
files are written into a temporary folder and moved into place only when it is complete,
so a half-written job is never read as finished, and finished jobs are skipped when the
sweep is started again; an interrupted training resumes from its last checkpoint.

Results of a job `<algo>-<scenario>-s<seed>` under the results folder:
`progress.csv` (the learning curve), `episodes.csv` (one row per evaluation episode),
`summary.json` (return, success at each checkpoint, termination causes, wall-clock, steps,
the command) and `model.pt` (the agent's weights). Runs in progress live under
`runs/reproduce/`.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

EVALUATION_SEED_OFFSET = 10_000
EVALUATION_EPISODES = 50
ALGORITHM_OBSERVATIONS = {"ddqn": "latent", "td3": "latent", "sac": "latent", "ddpg": "front"}


@dataclass(frozen=True)
class Job:
    algo: str
    scenario: str
    seed: int
    steps: int
    observation: str = ""
    eval_every: int = 5000
    eval_steps: int = 1000
    episodes: int = EVALUATION_EPISODES
    overrides: dict = field(default_factory=dict, hash=False, compare=False)  # the agent's config
    variant: str = ""  # names a changed setting (ablations); part of the job's name
    env_config: dict = field(default_factory=dict, hash=False, compare=False)  # the task's config

    @property
    def name(self) -> str:
        middle = f"-{self.variant}" if self.variant else ""
        return f"{self.algo}-{self.scenario}{middle}-s{self.seed}"

    @property
    def obs(self) -> str:
        return self.observation or ALGORITHM_OBSERVATIONS[self.algo]


def plan(quick: bool = False, seeds: int = 3) -> list[Job]:
    """The paper's experiments: DDQN, TD3 and SAC on dense traffic (`seeds` seeds) and on the
    empty roundabout (one seed), and the DDPG front-view baseline on the empty roundabout.

    Full budget: 200k decisions a run (the paper trained 140 to 200 "epochs" of unstated
    size); quick: 2k decisions, for a smoke test of the whole pipeline in minutes.
    """
    steps, every, eval_steps, episodes = (2_000, 1_000, 200, 5) if quick else (200_000, 5_000, 1_000, EVALUATION_EPISODES)
    jobs = [Job(a, "dense", s, steps, eval_every=every, eval_steps=eval_steps, episodes=episodes)
            for a in ("sac", "td3", "ddqn") for s in range(seeds)]
    jobs += [Job(a, "empty", 0, steps, eval_every=every, eval_steps=eval_steps, episodes=episodes) for a in ("sac", "td3", "ddqn")]
    jobs.append(Job("ddpg", "empty", 0, steps, eval_every=every, eval_steps=eval_steps, episodes=episodes))
    return jobs


def run_job(job: Job, results: Path, work: Path, threads: int = 1, progress: bool = False) -> dict:
    """Train, evaluate and publish one job; returns its summary.

    A job already published with the same budget is skipped; one published with another
    budget is trained on (from its checkpoint, if the run folder is still there) and
    replaced once the new results are complete.
    """
    import torch

    from drlurban.agents.loop import evaluate, train

    final = Path(results) / job.name
    if (final / "summary.json").is_file():
        published = json.loads((final / "summary.json").read_text())
        if published["job"]["steps"] == job.steps:
            return published
    torch.set_num_threads(threads)
    run_dir = Path(work) / job.name
    env_kwargs = {"scenario": job.scenario, "observation": job.obs,
                  "action_type": "discrete" if job.algo == "ddqn" else "continuous"}
    if job.env_config:
        env_kwargs["config"] = job.env_config
    start = time.time()
    resume = (run_dir / "checkpoint.pt").is_file()
    train(job.algo, "drlurban/Roundabout-v0", steps=job.steps, seed=job.seed, run_dir=run_dir,
          env_kwargs=env_kwargs, config=job.overrides or None, eval_every=job.eval_every,
          eval_steps=job.eval_steps, resume=resume, progress=progress)
    train_seconds = time.time() - start
    staging = Path(results) / f".{job.name}.partial"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    evaluation_seed = EVALUATION_SEED_OFFSET + job.seed
    outcome = evaluate(run_dir, episodes=job.episodes, seed=evaluation_seed, csv_path=staging / "episodes.csv")
    for name in ("progress.csv", "model.pt", "config.json"):
        shutil.copy2(run_dir / name, staging / name)
    summary = {k: v for k, v in outcome.items() if k != "per_episode"}
    summary.update({
        "job": asdict(job),
        "evaluation_seed": evaluation_seed,
        "train_seconds_this_session": round(train_seconds, 1),
        "command": "python -m drlurban " + " ".join(sys.argv[1:]) if sys.argv else None,
    })
    (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if final.exists():
        shutil.rmtree(final)
    os.replace(staging, final)
    return summary


class LocalRunner:
    """Runs jobs in a local process pool (`workers` processes, one torch thread each)."""

    def __init__(self, workers: int = 2):
        self.workers = workers

    def run(self, jobs: list[Job], results: Path, work: Path) -> dict[str, dict | Exception]:
        outcomes: dict[str, dict | Exception] = {}
        with ProcessPoolExecutor(max_workers=self.workers) as pool:
            futures = {pool.submit(run_job, job, results, work): job for job in jobs}
            for future in as_completed(futures):
                job = futures[future]
                try:
                    outcomes[job.name] = future.result()
                    print(f"finished {job.name}", flush=True)
                except Exception as error:  # reported with its job, the others go on
                    outcomes[job.name] = error
                    print(f"FAILED {job.name}: {error!r}", flush=True)
        return outcomes


RUNNERS = {"local": LocalRunner}


def add_parsers(commands) -> None:
    p = commands.add_parser("reproduce", help="train and evaluate the paper's agents, then print the table")
    p.add_argument("--quick", action="store_true", help="tiny budgets: the whole pipeline in minutes")
    p.add_argument("--seeds", type=int, default=3, help="seeds per algorithm on dense traffic (default 3)")
    p.add_argument("--steps", type=int, default=None, help="decisions per run instead of the plan's (200k; 2k with --quick)")
    p.add_argument("--only", default=None, help="comma-separated job names or algorithms to run (default: all)")
    p.add_argument("--backend", default="local", help=f"runner (default local; accepted: {sorted(RUNNERS)})")
    p.add_argument("--workers", type=int, default=2, help="local processes (default 2)")
    p.add_argument("--results", type=Path, default=None, help="default data/results (runs/quick-results with --quick)")
    p.add_argument("--work", type=Path, default=Path("runs/reproduce"), help="runs in progress (default runs/reproduce)")
    p.set_defaults(func=_reproduce)

    p = commands.add_parser("table", help="print the success-rate table from finished results")
    p.add_argument("--results", type=Path, default=Path("data/results"))
    p.add_argument("--scenario", default="dense", choices=["dense", "empty"])
    p.set_defaults(func=_table)


def _reproduce(args) -> int:
    if args.backend not in RUNNERS:
        raise SystemExit(f"unknown backend {args.backend!r}; accepted: {sorted(RUNNERS)}")
    jobs = plan(quick=args.quick, seeds=args.seeds)
    if args.steps is not None:
        if args.steps < 1:
            raise SystemExit(f"--steps must be a positive number of decisions, got {args.steps}")
        jobs = [replace(job, steps=args.steps) for job in jobs]
    if args.only:
        wanted = {w.strip() for w in args.only.split(",")}
        jobs = [j for j in jobs if j.name in wanted or j.algo in wanted]
        if not jobs:
            raise SystemExit(f"--only {args.only!r} matches no job; jobs: {[j.name for j in plan(args.quick, args.seeds)]}")
    results = args.results or (Path("runs/quick-results") if args.quick else Path("data/results"))
    work = args.work / ("quick" if args.quick else "full")
    outcomes = RUNNERS[args.backend](workers=args.workers).run(jobs, results, work)
    failed = [name for name, outcome in outcomes.items() if isinstance(outcome, Exception)]
    _print_table(results, "dense")
    return 1 if failed else 0


def _table(args) -> int:
    _print_table(args.results, args.scenario)
    return 0


def _print_table(results: Path, scenario: str) -> None:
    from drlurban.results_table import format_table, load_runs, success_table

    print(format_table(success_table(load_runs(results), scenario)))
