"""The reproduction: `python -m drlurban reproduce` and `python -m drlurban table`.

A sweep is a list of independent jobs (algorithm x scenario x seed), each a training run
followed by a 50-episode evaluation on seeds that no training or tuning run used (env seeds
derived from 10000 + the run's seed; training uses the run's seed). A runner executes
the jobs, one torch thread each: by default in local processes (`LocalRunner`), or as Ray
tasks on a cluster (`--backend ray`, drlurban.experiments.ray_backend); both publish the same files.
A job's files are written into a staging folder and moved into place when complete, its
summary last, so a half-written job is never read as finished, and finished jobs are
skipped when the sweep is started again. An interrupted training resumes from its last
checkpoint; a run that fails, or whose process dies, is reported with its log and tried
once more. A published run or a checkpoint made with other settings than its job's (an
agent's default changed since) is neither skipped nor trained on: the runner stops and names
the folders and settings (`check_settings`), and moves or deletes nothing.

Results of a job `<algo>-<scenario>-s<seed>` under the results folder:
`progress.csv` (the learning curve), `episodes.csv` (one row per evaluation episode),
`summary.json` (return, success at each checkpoint, termination causes, wall-clock, steps,
the command), `model.pt` (the agent's weights) and `config.json` (the training settings).
Runs in progress live under `runs/reproduce/`: the run folder `<name>/` (checkpoints) and
its log `<name>.log` (each attempt, a line per evaluation, the error that stopped it).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from drlurban.experiments.jobs import EVALUATION_EPISODES, Job, SettingsChanged
from drlurban.sim.checks import positive_int
from drlurban.experiments.local_runner import LocalRunner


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


BACKENDS = ("local", "ray")


def make_runner(backend: str = "local", workers: int = 2, address: str | None = None):
    """The runner of the command lines: "local" (`workers` local processes) or "ray"
    (Ray tasks on the cluster at `address`, or on a local Ray instance of `workers` CPUs)."""
    if backend == "local":
        if address:
            raise SystemExit("--address is for --backend ray")
        return LocalRunner(workers)
    if backend == "ray":
        from drlurban.experiments.ray_backend import RayRunner

        try:
            return RayRunner(workers, address)
        except ImportError as error:
            raise SystemExit(str(error)) from error
    raise SystemExit(f"unknown backend {backend!r}; accepted: {list(BACKENDS)}")


def add_parsers(commands) -> None:
    p = commands.add_parser("reproduce", help="train and evaluate the paper's agents, then print the table")
    p.add_argument("--quick", action="store_true", help="tiny budgets: the whole pipeline in minutes")
    p.add_argument("--seeds", type=positive_int, default=3, help="seeds per algorithm on dense traffic (default 3)")
    p.add_argument("--steps", type=positive_int, default=None, help="decisions per run instead of the plan's (200k; 2k with --quick)")
    p.add_argument("--only", default=None, help="comma-separated job names or algorithms to run (default: all)")
    add_backend_arguments(p)
    p.add_argument("--results", type=Path, default=None, help="default data/results (runs/quick-results with --quick)")
    p.add_argument("--work", type=Path, default=Path("runs/reproduce"), help="runs in progress (default runs/reproduce)")
    p.set_defaults(func=_reproduce)

    p = commands.add_parser("table", help="print the success-rate table from finished results")
    p.add_argument("--results", type=Path, default=Path("data/results"))
    p.add_argument("--scenario", default="dense", choices=["dense", "empty"])
    p.add_argument("--failures", action="store_true",
                   help="also print how each run's evaluation episodes ended and its collisions by kind")
    p.set_defaults(func=_table)


def add_backend_arguments(p) -> None:
    """--backend, --workers and --address, shared by `reproduce` and `ablate`."""
    p.add_argument("--backend", default="local", choices=BACKENDS,
                   help="local: processes on this machine (default); ray: Ray tasks on a cluster (pip install -e .[ray])")
    p.add_argument("--workers", type=positive_int, default=2,
                   help="runs at a time on this machine (default 2): local processes, or the CPUs of the Ray instance "
                        "started for the sweep when no --address is given")
    p.add_argument("--address", default=None,
                   help="with --backend ray: the cluster to use, e.g. HEAD:6379, or auto for the one `ray start` "
                        "started on this machine (default: a new local Ray instance)")


def _reproduce(args) -> int:
    runner = make_runner(args.backend, args.workers, args.address)
    jobs = plan(quick=args.quick, seeds=args.seeds)
    if args.steps is not None:
        jobs = [replace(job, steps=args.steps) for job in jobs]
    if args.only:
        wanted = {w.strip() for w in args.only.split(",")}
        jobs = [j for j in jobs if j.name in wanted or j.algo in wanted]
        if not jobs:
            raise SystemExit(f"--only {args.only!r} matches no job; jobs: {[j.name for j in plan(args.quick, args.seeds)]}")
    results = args.results or (Path("runs/quick-results") if args.quick else Path("data/results"))
    work = args.work / ("quick" if args.quick else "full")
    try:
        outcomes = runner.run(jobs, results, work)
    except SettingsChanged as error:
        raise SystemExit(str(error)) from error
    failed = [name for name, outcome in outcomes.items() if isinstance(outcome, Exception)]
    _print_table(results, "dense")
    return 1 if failed else 0


def _table(args) -> int:
    _print_table(args.results, args.scenario)
    if args.failures:
        from drlurban.experiments.results_table import failure_table, format_failures, load_runs

        print("\n" + format_failures(failure_table(load_runs(args.results), args.scenario)))
    return 0


def _print_table(results: Path, scenario: str) -> None:
    from drlurban.experiments.results_table import format_table, load_runs, success_table

    print(format_table(success_table(load_runs(results), scenario)))
