"""The reproduction: `python -m drlurban reproduce` and `python -m drlurban table`.

A sweep is a list of independent jobs (algorithm x scenario x seed), each a training run
followed by a 50-episode evaluation on seeds that no training or tuning run used (env seeds
derived from 10000 + the run's seed; training uses the run's seed). A runner executes
the jobs, one torch thread each: by default in local processes (`LocalRunner`), or as Ray
tasks on a cluster (`--backend ray`, drlurban.ray_backend); both publish the same files.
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

import json
import multiprocessing
import multiprocessing.connection
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from drlurban.run_log import ProgressLines, RunLog, attempt_line, failure_reason, log_path, log_tail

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

    def env_kwargs(self) -> dict:
        """The keywords of the job's task env (gymnasium.make), as `train` makes them."""
        from drlurban.agents.cli import env_kwargs_for

        kwargs = env_kwargs_for(self.algo, self.scenario, self.obs)
        if self.env_config:
            kwargs["config"] = self.env_config
        return kwargs

    def settings(self) -> dict:
        """What the job's run is trained with, as its config.json records it: the agent's
        whole config (defaults and overrides) and the env's keywords."""
        from drlurban.agents import make_config

        return json.loads(json.dumps({"config": asdict(make_config(self.algo, self.overrides or None)),
                                      "env_kwargs": self.env_kwargs()}))


class SettingsChanged(ValueError):
    """A published run or a checkpoint of a job was made with other settings than the job's
    (an agent's default changed since, say): it is neither skipped nor trained on."""


def settings_changes(job: Job, run_folder: Path) -> list[str]:
    """How the settings recorded in `run_folder/config.json` differ from the job's, one line
    a setting ("config.gamma: 0.99 in the run, 0.95 now"); empty where they agree or where
    the folder holds no config.json."""
    path = Path(run_folder) / "config.json"
    if not path.is_file():
        return []
    recorded, wanted = json.loads(path.read_text()), job.settings()
    changes = []
    for part in ("config", "env_kwargs"):
        have, want = recorded.get(part, {}), wanted[part]
        for key in sorted(set(have) | set(want)):
            if have.get(key, "(unset)") != want.get(key, "(unset)"):
                changes.append(f"{part}.{key}: {have.get(key, '(unset)')!r} in the run, {want.get(key, '(unset)')!r} now")
    return changes


def check_settings(jobs: list[Job], results: Path, work: Path) -> None:
    """Raises SettingsChanged, naming each folder and setting, if a job's published run or
    its run folder (checkpoints) was made with other settings than the job's. Nothing is
    moved or deleted: the message says what to do."""
    problems = []
    for job in jobs:
        for folder in (Path(results) / job.name, Path(work) / job.name):
            changes = settings_changes(job, folder)
            if changes:
                problems.append(f"{folder}: " + "; ".join(changes))
    if problems:
        raise SettingsChanged(
            "these runs were made with other settings than their jobs have now, so they can be neither "
            "skipped as finished nor trained on; move them away (or choose other --results / --work "
            "folders) to train the jobs anew:\n  " + "\n  ".join(problems))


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


ATTEMPTS = 2  # a run that fails, or whose worker dies, is tried once more
SUMMARY_STAGED = "summary.json.partial"  # a staged summary.json's name until the job is in place


def published(job: Job, results: Path) -> dict | None:
    """The summary of `job` if it is published under `results` with the same budget."""
    path = Path(results) / job.name / "summary.json"
    if path.is_file():
        summary = json.loads(path.read_text())
        if summary["job"]["steps"] == job.steps:
            return summary
    return None


def run_job(job: Job, results: Path, work: Path, threads: int = 1, progress: bool = False, report=None) -> dict:
    """Train, evaluate and publish one job; returns its summary.

    A job already published with the same budget is skipped; one published with another
    budget is trained on (from its checkpoint, if the run folder is still there) and
    replaced once the new results are complete.
    """
    check_settings([job], results, work)
    summary = published(job, results)
    if summary is not None:
        return summary
    return publish(job.name, train_and_evaluate(job, work, threads=threads, progress=progress, report=report), results)


def train_and_evaluate(job: Job, work: Path, *, command: str | None = None, attempt: int = 1, threads: int = 1,
                       progress: bool = False, report=None) -> dict[str, bytes]:
    """Trains `job` in `work/<name>` (resuming from its checkpoint), evaluates it and returns
    its result files, name -> contents, for `publish`. Each step is a line of the run's log
    `work/<name>.log` (the full error too, if it fails), also passed to `report`.
    `command`: the one recorded in the summary (default: this process's)."""
    import torch

    from drlurban.agents.loop import evaluate, train

    run_dir = Path(work) / job.name
    log = RunLog(log_path(job, work), report)
    log.write(attempt_line(attempt, ATTEMPTS))
    try:
        torch.set_num_threads(threads)
        env_kwargs = job.env_kwargs()
        start = time.time()
        trained = _trained_steps(run_dir)
        if trained < job.steps:  # a run trained to its budget (stopped while evaluating) is only evaluated
            if trained:
                log.write(f"resuming from the checkpoint at step {trained}")
            with ProgressLines(run_dir / "progress.csv", job.steps, log):
                train(job.algo, "drlurban/Roundabout-v0", steps=job.steps, seed=job.seed, run_dir=run_dir,
                      env_kwargs=env_kwargs, config=job.overrides or None, eval_every=job.eval_every,
                      eval_steps=job.eval_steps, resume=trained > 0, overwrite=trained == 0, progress=progress)
        train_seconds = time.time() - start
        log.write(f"evaluating {job.episodes} episodes")
        evaluation_seed = EVALUATION_SEED_OFFSET + job.seed
        with tempfile.TemporaryDirectory() as tmp:
            outcome = evaluate(run_dir, episodes=job.episodes, seed=evaluation_seed, csv_path=Path(tmp) / "episodes.csv")
            files = {"episodes.csv": (Path(tmp) / "episodes.csv").read_bytes()}
        for name in ("progress.csv", "model.pt", "config.json"):
            files[name] = (run_dir / name).read_bytes()
        summary = {k: v for k, v in outcome.items() if k != "per_episode"}
        summary.update({
            "job": asdict(job),
            "evaluation_seed": evaluation_seed,
            "train_seconds_this_session": round(train_seconds, 1),
            "command": command if command is not None else command_line(),
        })
        files["summary.json"] = (json.dumps(summary, indent=2) + "\n").encode()
        log.write(f"done: return {summary['return_mean']:.2f}, goal reached in {_share(summary, 'goal')}")
        return files
    except Exception as error:
        log.write(f"failed: {error!r}", traceback.format_exc())
        raise


def publish(name: str, files: dict[str, bytes], results: Path) -> dict:
    """Writes a job's result files to `results/<name>` and returns its summary.

    A job counts as finished when its folder holds `summary.json` (the table and the
    skipping of finished jobs go by it). The files are written into a staging folder that
    replaces the published one in one rename; summary.json is renamed in last, so an
    interrupted publication is never read as finished.
    """
    results = Path(results)
    final, staging = results / name, results / f".{name}.partial"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    for filename, data in files.items():
        (staging / (SUMMARY_STAGED if filename == "summary.json" else filename)).write_bytes(data)
    if final.exists():
        shutil.rmtree(final)
    os.replace(staging, final)
    os.replace(final / SUMMARY_STAGED, final / "summary.json")
    return json.loads(files["summary.json"])


def _trained_steps(run_dir: Path) -> int:
    """The step of a run folder's checkpoint (0 without one)."""
    if not (run_dir / "checkpoint.pt").is_file():
        return 0
    import torch

    return int(torch.load(run_dir / "checkpoint.pt", weights_only=False)["step"])


def _share(summary: dict, checkpoint: str) -> str:
    reach = summary.get("reach") or {}
    return f"{reach[checkpoint]:.0%}" if checkpoint in reach else "n/a"


def command_line() -> str | None:
    return "python -m drlurban " + " ".join(sys.argv[1:]) if sys.argv else None


class RunFailed(Exception):
    """A run that failed or whose worker died: its name, the attempt, why, and its log."""

    def __init__(self, name: str, attempt: int, reason: str, log: str, tail: list[str]):
        super().__init__(name, attempt, reason, log, tail)
        self.name, self.attempt, self.reason, self.log, self.tail = name, attempt, reason, log, tail

    def __str__(self) -> str:
        then = "trying it once more" if self.attempt < ATTEMPTS else "giving up"
        lines = [f"FAILED {self.name} (attempt {self.attempt} of {ATTEMPTS}; {then}): {self.reason}",
                 f"  log {self.log}" + (", last lines:" if self.tail else " (empty)")]
        return "\n".join(lines + ["    " + line for line in self.tail])


def split_published(jobs: list[Job], results: Path) -> tuple[dict[str, dict], list[Job]]:
    """The summaries of the jobs already published (each announced) and the jobs to run."""
    done, todo = {}, []
    for job in jobs:
        summary = published(job, results)
        if summary is None:
            todo.append(job)
        else:
            done[job.name] = summary
            print(f"{job.name}: already finished in {Path(results) / job.name}", flush=True)
    return done, todo


class LocalRunner:
    """Runs jobs in local processes (`workers` at a time, one torch thread each), one
    process a job, so that a process that dies is known by its job: its failure is reported
    with the job's log, and the job is tried once more, resuming from its checkpoint."""

    def __init__(self, workers: int = 2):
        self.workers = workers

    def run(self, jobs: list[Job], results: Path, work: Path) -> dict[str, dict | Exception]:
        results, work = Path(results), Path(work)
        check_settings(jobs, results, work)
        outcomes: dict[str, dict | Exception]
        outcomes, todo = split_published(jobs, results)
        waiting = [(job, 1) for job in todo]
        running: dict = {}  # process -> (job, attempt)
        previous = _exit_on_sigterm()
        try:
            while waiting or running:
                while waiting and len(running) < self.workers:
                    job, attempt = waiting.pop(0)
                    process = multiprocessing.Process(target=_local_job, args=(job, results, work, attempt),
                                                      name=job.name, daemon=True)
                    process.start()
                    running[process] = (job, attempt)
                multiprocessing.connection.wait([p.sentinel for p in running])
                for process in [p for p in running if p.exitcode is not None]:
                    job, attempt = running.pop(process)
                    summary = published(job, results) if process.exitcode == 0 else None
                    if summary is not None:
                        outcomes[job.name] = summary
                        print(f"{job.name}: published in {results / job.name}", flush=True)
                        continue
                    tail = log_tail(log_path(job, work))
                    if process.exitcode < 0:
                        reason = f"its process was killed (signal {signal.Signals(-process.exitcode).name})"
                    else:
                        reason = failure_reason(tail) or f"its process ended with exit code {process.exitcode}"
                    failure = RunFailed(job.name, attempt, reason, str(log_path(job, work)), tail)
                    print(failure, flush=True)
                    if attempt < ATTEMPTS:
                        waiting.append((job, attempt + 1))
                    else:
                        outcomes[job.name] = failure
        finally:
            for process in running:  # their checkpoints stay: started again, they resume
                process.terminate()
            for process in running:
                process.join()
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
        return outcomes


def _exit_on_sigterm():
    """Makes SIGTERM (`kill`, a scheduler stopping the job) end the runner through its
    `finally`, which stops the run processes, instead of leaving them running unwatched.
    Returns the previous handler (None where it cannot be set: not the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    return signal.signal(signal.SIGTERM, stop)


def _local_job(job: Job, results: Path, work: Path, attempt: int) -> None:
    def report(line: str) -> None:
        print(f"{job.name}: {line}", flush=True)

    try:
        publish(job.name, train_and_evaluate(job, work, attempt=attempt, report=report), results)
    except Exception:  # in the run's log; the runner reports it
        sys.exit(1)


BACKENDS = ("local", "ray")


def make_runner(backend: str = "local", workers: int = 2, address: str | None = None):
    """The runner of the command lines: "local" (`workers` local processes) or "ray"
    (Ray tasks on the cluster at `address`, or on a local Ray instance of `workers` CPUs)."""
    if backend == "local":
        if address:
            raise SystemExit("--address is for --backend ray")
        return LocalRunner(workers)
    if backend == "ray":
        from drlurban.ray_backend import RayRunner

        try:
            return RayRunner(workers, address)
        except ImportError as error:
            raise SystemExit(str(error)) from error
    raise SystemExit(f"unknown backend {backend!r}; accepted: {list(BACKENDS)}")


def add_parsers(commands) -> None:
    p = commands.add_parser("reproduce", help="train and evaluate the paper's agents, then print the table")
    p.add_argument("--quick", action="store_true", help="tiny budgets: the whole pipeline in minutes")
    p.add_argument("--seeds", type=int, default=3, help="seeds per algorithm on dense traffic (default 3)")
    p.add_argument("--steps", type=int, default=None, help="decisions per run instead of the plan's (200k; 2k with --quick)")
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
    p.add_argument("--workers", type=int, default=2,
                   help="runs at a time on this machine (default 2): local processes, or the CPUs of the Ray instance "
                        "started for the sweep when no --address is given")
    p.add_argument("--address", default=None,
                   help="with --backend ray: the cluster to use, e.g. HEAD:6379, or auto for the one `ray start` "
                        "started on this machine (default: a new local Ray instance)")


def _reproduce(args) -> int:
    runner = make_runner(args.backend, args.workers, args.address)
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
        from drlurban.results_table import failure_table, format_failures, load_runs

        print("\n" + format_failures(failure_table(load_runs(args.results), args.scenario)))
    return 0


def _print_table(results: Path, scenario: str) -> None:
    from drlurban.results_table import format_table, load_runs, success_table

    print(format_table(success_table(load_runs(results), scenario)))
