"""The reproduction: `python -m drlurban reproduce` and `python -m drlurban table`.

The plan (`plan`, its rows in ROWS) retrains the paper's Table I on the paper-budget VAE:
DDQN, TD3 and SAC on dense traffic with PLAN_SEEDS seeds each and on the empty roundabout,
the DDPG front-view baseline there, and an extra row beyond the paper, SAC + motion, the
state the perception study kept; its encoder and greedy actions in float64 (PLAN_PRECISION),
so that its published episodes replay on any x86-64 CPU (with numpy's AVX-512 loops off, as
`import drlurban` leaves them: drlurban.sim.numpy_loops). What the paper leaves open is chosen on the validation
stream by the ablation studies (`ablations.choose`), never on test episodes: DDQN's action
set, temperature, reward scale and epsilon on the empty roundabout by the `ddqn_empty` study,
its temperature and discount on dense traffic by `ddqn_dense` (built on `ddqn_empty`'s choice),
SAC's temperature (fixed or learned) by `sac_entropy`, the motion row's state by `perception`
(its temperature that of the perception study's runs, fixed). A run trains 200k decisions,
longer on dense traffic where the row's learning curve still rose at 200k (`budgets`). A row's runs on a scenario take
the studies run on that scenario, where the row has any (`Row.studies_on`). For a row whose
study is unfinished, `reproduce` first runs the study's unfinished runs (into `--ablations`),
then the plan; with `--no-studies` (and `plan()` itself) it refuses the row, naming the command
that finishes the study.

A sweep is a list of independent jobs (algorithm x scenario x seed), each a training run;
its agents saved in the last half of training are scored on validation episodes, the best
is published, and it and the last agent are scored on TEST_EPISODES test episodes (env
seeds of a stream no training or tuning run used; `drlurban.task.vocabulary`). A runner
executes the jobs, one torch thread each: by default in local processes (`LocalRunner`),
or as Ray tasks on a cluster (`--backend ray`, drlurban.experiments.ray_backend); both
publish the same files. A job's files are written into a staging folder and moved into
place when complete, its summary last, so a half-written job is never read as finished,
and finished jobs are skipped when the sweep is started again. An interrupted training
resumes from its last checkpoint, and runs in progress go before new ones; a run that
fails, or whose process dies, is reported with its log and tried once more. A published run or a checkpoint made with other settings than
its job's (an agent's default changed since) is neither skipped nor trained on: the runner
stops and names the folders and settings (`check_settings`), and moves or deletes nothing.

Results of a job `<algo>-<scenario>[-<variant>]-s<seed>` under the results folder
(PLAN_RESULTS until the retrained table replaces data/results): `progress.csv` (the learning
curve), `episodes.csv` (one row per test episode), `summary.json` (return, success at each
checkpoint, termination causes, wall-clock, steps, the command, the selection), `model.pt`
(the agent's weights) and `config.json` (the training settings, the VAE's SHA-256).
Runs in progress live under `runs/reproduce/full/` (`runs/reproduce/quick/` with --quick): the run folder `<name>/` (checkpoints) and
its log `<name>.log` (each attempt, a line per evaluation, the error that stopped it).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from drlurban.experiments import ablations, budgets
from drlurban.experiments.jobs import Job, SettingsChanged
from drlurban.experiments.runners import add_backend_arguments, make_runner
from drlurban.sim.checks import positive_int
from drlurban.vae.model import PAPER_BUDGET_WEIGHTS


#: The plan's VAE: the one trained at the paper's budget (100 epochs at lr 1e-4; data/vae/README.md)
PLAN_VAE = PAPER_BUDGET_WEIGHTS
#: Seeds an algorithm on dense traffic, and test episodes a seed: data/results/power.md's
#: recommendation (10 x 100 tells 50 % from 60 % at the goal with 80 % power).
PLAN_SEEDS = 10
TEST_EPISODES = 100
EMPTY_SEEDS = 3  # each algorithm on the empty roundabout (the paper shows curves, no table)
PLAN_RESULTS = Path("data/retraining")  # until the retrained table replaces data/results
FULL_STEPS = budgets.BASE_STEPS  # a run's decisions; some dense rows train longer (budgets.DENSE_STEPS)
#: The arithmetic of the plan's encoder and greedy actions (the latent observation's and every
#: agent's `precision`): in float64 the published episodes repeat on any x86-64 CPU (the
#: simulation's numpy loops as drlurban.sim.numpy_loops sets them), where float32 rounds by the
#: instruction set and replays there drive other episodes (drlurban.agents.common.Agent.greedy).
#: Exploring and learning stay float32.
PLAN_PRECISION = "float64"


@dataclass(frozen=True)
class Row:
    """A row of the plan: an algorithm, on the plan's VAE; `studies` names the ablation
    comparisons whose chosen variants supply the settings the paper leaves open, on each
    scenario those of `studies_on`, their choices combined (none: the paper's settings as
    they are)."""

    key: str  # how --only names it
    algo: str
    variant: str = ""  # part of its jobs' names ("sac-dense-motion-s0")
    studies: tuple[str, ...] = ()
    scenarios: tuple[str, ...] = ("dense", "empty")

    def studies_on(self, scenario: str) -> tuple[str, ...]:
        """The studies whose choices set this row's runs on `scenario`: those run on that
        scenario where the row has any, else all of them (SAC's temperature, studied on dense
        traffic, also sets its runs on the empty roundabout)."""
        own = tuple(s for s in self.studies if ablations.study_scenario(s) == scenario)
        return own or self.studies


ROWS = (
    Row("sac", "sac", studies=("sac_entropy",)),  # the temperature: fixed alpha 0.2 or learned (the paper's is a reward scale)
    Row("td3", "td3"),
    # the action set, kappa, reward scale, epsilon, the discount: the paper leaves them open
    Row("ddqn", "ddqn", studies=("ddqn_empty", "ddqn_dense")),
    Row("sac-motion", "sac", variant="motion", studies=("perception",), scenarios=("dense",)),  # ours + motion
    Row("ddpg", "ddpg", scenarios=("empty",)),  # the paper's front-view baseline
)


class StudyUnfinished(ValueError):
    """A row whose settings a study chooses was asked for before the study is finished;
    `studies` names the unfinished studies."""

    def __init__(self, message: str, studies: list[str]):
        super().__init__(message)
        self.studies = studies


def study_choices(results: Path | None = None) -> dict[str, str | None]:
    """The variant each study of the plan keeps (`ablations.choose`, validation stream
    only), or None while the study has unfinished runs."""
    table = ablations.summary_table(results or ablations.RESULTS)
    return {study: ablations.choose(table, study) for row in ROWS for study in row.studies}


def row_settings(row: Row, chosen: dict[str, str], scenario: str = "dense") -> tuple[dict, dict] | None:
    """The task config and agent overrides of `row`'s jobs on `scenario`, given its studies'
    choices (`chosen`: study -> variant): the plan's VAE and PLAN_PRECISION, plus the settings
    of the variant each of `row.studies_on(scenario)` chose (two studies that set one setting
    to different values are refused). None for the motion row when its study kept the paper's
    state (the paper-faithful SAC row is then the row to read)."""
    latent = {"vae": PLAN_VAE, "precision": PLAN_PRECISION} if row.algo != "ddpg" else {}
    env, agent, observation = {}, {}, {}  # the studies' settings, combined
    studies = row.studies_on(scenario)
    for study in studies:
        variant = ablations.VARIANTS[chosen[study]]
        if row.variant == "motion" and variant.name == "vae_paper":
            return None
        settings = dict(variant.env_config or {})
        for merged, part in ((observation, settings.pop("observation_config", {})), (env, settings),
                             (agent, variant.agent_config or {})):
            clash = {k for k in part if k in merged and merged[k] != part[k]}
            if clash:
                raise ValueError(f"the studies {list(studies)} of row {row.key!r} set {sorted(clash)} differently")
            merged.update(part)
    if latent or observation:  # a study's own encoder (the velocity bird-view's) replaces the plan's
        env["observation_config"] = {**latent, **observation}
    return env, {**agent, "precision": PLAN_PRECISION}


def plan(quick: bool = False, seeds: int | None = None, only: str | None = None,
         choices: dict[str, str | None] | None = None) -> list[Job]:
    """The retrained Table I: every row of ROWS on the plan's VAE, DDQN, TD3, SAC and SAC +
    motion on dense traffic with `seeds` seeds (default PLAN_SEEDS; 1 with `quick`), DDQN,
    TD3 and SAC on the empty roundabout with up to EMPTY_SEEDS, and the DDPG front-view
    baseline there (one seed). Seed by seed (every row's seed 0 first), so a table of fewer
    seeds can be read while the plan goes on.
    `only`: comma-separated row keys ("sac", "sac-motion", ...), scenarios or job names.
    `choices`: the studies' choices (default `study_choices()`); a chosen row whose study is
    unfinished raises StudyUnfinished.

    Full budget: 200k decisions a run, more on dense traffic where a row's learning curve
    still rose at 200k (`budgets.steps`: the paper trained 140 to 200 "epochs" of unstated
    size), TEST_EPISODES test episodes a seed; quick: 2k decisions and 5 episodes, for a
    smoke test of the whole pipeline in minutes, taking for a study that has made no choice
    yet its paper setting (its first variant), and for the perception study its motion variant.
    """
    steps, every, eval_steps, episodes = (2_000, 1_000, 200, 5) if quick else (FULL_STEPS, 5_000, 1_000, TEST_EPISODES)
    seeds = seeds or (1 if quick else PLAN_SEEDS)
    wanted = {w.strip() for w in (only or "").split(",") if w.strip()}
    names = []
    for row in ROWS:
        for scenario in row.scenarios:
            count = 1 if row.algo == "ddpg" else (seeds if scenario == "dense" else min(seeds, EMPTY_SEEDS))
            names += [(row, scenario, seed, Job(row.algo, scenario, seed, steps, variant=row.variant).name)
                      for seed in range(count)]
    if wanted:
        known = {r.key for r in ROWS} | {"dense", "empty"} | {n for *_, n in names}
        if wanted - known:
            raise ValueError(f"--only {sorted(wanted - known)} matches no row, scenario or job; accepted: rows "
                             f"{[r.key for r in ROWS]}, scenarios ['dense', 'empty'] or job names like 'sac-dense-s0'")
        names = [n for n in names if n[3] in wanted or n[0].key in wanted or n[1] in wanted]
    studies = {study for row, *_ in names for study in row.studies}
    if studies and choices is None:
        choices = study_choices()
    choices = dict(choices or {})
    if quick:
        choices = {s: choices.get(s) or ablations.COMPARISONS[s][1][-1 if s == "perception" else 0] for s in studies}
    unfinished = sorted(s for s in studies if not choices.get(s))
    if unfinished:
        rows = sorted({row.key for row, *_ in names if set(row.studies) & set(unfinished)})
        others = [r.key for r in ROWS if not set(r.studies) & set(unfinished)]
        raise StudyUnfinished(
            f"the settings of row(s) {rows} are chosen by the ablation stud{'ies' if len(unfinished) > 1 else 'y'} "
            f"{unfinished}, not finished yet (data/ablations/summary.md): "
            f"run `python -m drlurban ablate --only {','.join(unfinished)} --workers 2` first, or leave the row(s) out "
            f"(--only {','.join(others)})", unfinished)
    jobs = []
    for row, scenario, seed, _ in sorted(names, key=lambda n: (n[2], n[1] != "dense", ROWS.index(n[0]))):
        settings = row_settings(row, {study: choices[study] for study in row.studies}, scenario)
        if settings is None:
            continue
        env, agent = settings
        budget = steps if quick else budgets.steps(row.key, scenario)
        jobs.append(Job(row.algo, scenario, seed, budget, variant=row.variant, env_config=env, overrides=agent,
                        eval_every=every, eval_steps=eval_steps, episodes=episodes))
    return jobs


def add_parsers(commands) -> None:
    p = commands.add_parser("reproduce", help="train and evaluate the paper's agents, then print the table")
    p.add_argument("--quick", action="store_true", help="tiny budgets: the whole pipeline in minutes")
    p.add_argument("--seeds", type=positive_int, default=None,
                   help=f"seeds per row on dense traffic (default {PLAN_SEEDS}, data/results/power.md; 1 with --quick)")
    p.add_argument("--steps", type=positive_int, default=None, help="decisions per run instead of the plan's (200k; on dense traffic "
                   + ", ".join(f"{row} {n // 1000}k" for row, n in budgets.DENSE_STEPS.items() if n != budgets.BASE_STEPS)
                   + ", budgets.DENSE_STEPS; 2k with --quick)")
    p.add_argument("--only", default=None,
                   help=f"comma-separated rows ({', '.join(r.key for r in ROWS)}), scenarios or job names (default: all)")
    add_backend_arguments(p)
    p.add_argument("--results", type=Path, default=None,
                   help=f"default {PLAN_RESULTS} (runs/quick-results with --quick)")
    p.add_argument("--work", type=Path, default=Path("runs/reproduce"), help="runs in progress (default runs/reproduce)")
    p.add_argument("--ablations", type=Path, default=ablations.RESULTS,
                   help=f"where the studies that choose DDQN's settings, SAC's temperature and the motion row are (default {ablations.RESULTS}); "
                        "their unfinished runs are run first")
    p.add_argument("--no-studies", action="store_true",
                   help="refuse the rows whose study is unfinished instead of running the study first")
    p.add_argument("--status", action="store_true",
                   help="train nothing: print each job's state (published, in progress, not started, waiting for its "
                        "study), the training hours so far and an estimate of the training and scoring to go")
    p.set_defaults(func=_reproduce)

    p = commands.add_parser("table", help="print the success-rate table from finished results")
    p.add_argument("--results", type=Path, default=Path("data/results"))
    p.add_argument("--scenario", default="dense", choices=["dense", "empty"])
    p.add_argument("--failures", action="store_true",
                   help="also print how each run's evaluation episodes ended and its collisions by kind")
    p.set_defaults(func=_table)


def _reproduce(args) -> int:
    if args.status:
        return _status(args)
    runner = make_runner(args.backend, args.workers, args.address)
    try:
        try:
            jobs = plan(quick=args.quick, seeds=args.seeds, only=args.only, choices=_choices(args))
        except StudyUnfinished as unfinished:
            if args.quick or args.no_studies:
                raise
            _run_studies(runner, unfinished.studies, args.ablations)
            jobs = plan(quick=args.quick, seeds=args.seeds, only=args.only, choices=_choices(args))
    except ValueError as error:  # a study that did not finish, or an --only that matches nothing
        raise SystemExit(str(error)) from error
    if args.steps is not None:
        jobs = [replace(job, steps=args.steps) for job in jobs]
    asked = {w.strip() for w in (args.only or "sac-motion").split(",")}
    if not any(job.variant == "motion" for job in jobs) and asked & {"sac-motion", "dense"}:
        print(f"no SAC + motion row: the perception study kept the paper's state ({args.ablations}/summary.md)")
    if not jobs:
        raise SystemExit(f"--only {args.only!r} leaves no job to run")
    results = args.results or (Path("runs/quick-results") if args.quick else PLAN_RESULTS)
    work = args.work / ("quick" if args.quick else "full")
    try:
        outcomes = runner.run(jobs, results, work)
    except SettingsChanged as error:
        raise SystemExit(str(error)) from error
    failed = [name for name, outcome in outcomes.items() if isinstance(outcome, Exception)]
    _print_table(results, "dense")
    return 1 if failed else 0


def _status(args) -> int:
    """`reproduce --status`: where the plan stands (drlurban.experiments.sweep_status); the rows
    of an unfinished study listed as waiting for it. Trains nothing."""
    from drlurban.experiments.sweep_status import format_status, sweep_status, to_go

    choices, waiting, studies = _choices(args), {}, []
    try:
        try:
            jobs = plan(quick=args.quick, seeds=args.seeds, only=args.only, choices=choices)
        except StudyUnfinished as unfinished:  # its rows' names do not depend on the choice: list them
            studies = unfinished.studies
            stand_in = {s: ablations.COMPARISONS[s][1][-1 if s == "perception" else 0] for s in unfinished.studies}
            jobs = plan(quick=args.quick, seeds=args.seeds, only=args.only, choices={**choices, **stand_in})
            pending = {(r.algo, r.variant): " and ".join(s for s in r.studies if s in unfinished.studies)
                       for r in ROWS if set(r.studies) & set(unfinished.studies)}
            waiting = {job.name: pending[(job.algo, job.variant)] for job in jobs if (job.algo, job.variant) in pending}
    except ValueError as error:  # an --only that matches nothing
        raise SystemExit(str(error)) from error
    if args.steps is not None:
        jobs = [replace(job, steps=args.steps) for job in jobs]
    results = args.results or (Path("runs/quick-results") if args.quick else PLAN_RESULTS)
    work = args.work / ("quick" if args.quick else "full")
    reference = () if args.quick else (args.ablations, Path("data/results"))
    print(format_status(*sweep_status(jobs, results, work, reference, workers=args.workers, waiting=waiting)))
    if studies and not args.quick:  # what `reproduce` runs before the rows that wait
        names = ",".join(studies)
        table, lines = sweep_status(ablations.plan(only=names), args.ablations, Path("runs/ablations"),
                                    (Path("data/results"),), workers=args.workers)
        print(f"\nbefore the rows that wait, the studies' runs (`python -m drlurban ablate --status --only {names}` "
              f"lists them): {lines[0]}; {to_go(table, args.workers)}")
    return 0


def _choices(args) -> dict[str, str | None]:
    """The studies' choices from the --ablations folder (none where it does not exist)."""
    return study_choices(args.ablations) if args.ablations.is_dir() else {}


def _run_studies(runner, studies: list[str], results: Path) -> None:
    """Runs the unfinished jobs of the `studies` the plan's rows need (into `results`, runs
    in progress under runs/ablations) and rewrites their summary, before the plan's own jobs."""
    jobs = ablations.plan(only=",".join(studies))
    print(f"first the ablation stud{'ies' if len(studies) > 1 else 'y'} {studies}, whose choices set rows of the "
          f"plan ({len(jobs)} runs, finished ones skipped; `python -m drlurban ablate --only {','.join(studies)}` "
          "alone does the same)", flush=True)
    runner.run(jobs, results, Path("runs/ablations"))
    ablations.write_summary(results)


def _table(args) -> int:
    _print_table(args.results, args.scenario)
    if args.failures:
        from drlurban.experiments.results_table import failure_table, format_failures, load_runs

        print("\n" + format_failures(failure_table(load_runs(args.results), args.scenario)))
    return 0


def _print_table(results: Path, scenario: str) -> None:
    from drlurban.experiments.results_table import format_table, load_runs, success_table

    print(format_table(success_table(load_runs(results), scenario)))
