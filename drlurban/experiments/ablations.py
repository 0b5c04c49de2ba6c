"""The ablations: `python -m drlurban ablate` and `python -m drlurban ablation-table`.

Each comparison changes one thing against its baseline, with the same algorithm, budget,
seeds and evaluation episodes; every variant is a job of the reproduction's runner, published
under `data/ablations/<algo>-<scenario>-<variant>-s<seed>/` with the same files. A job's last agent
is scored on the validation stream (`Job(stream="validation")`: 50 episodes of stream 2 on
base seed s, drlurban.task.vocabulary), never on the test stream of the success table: the
ablations are choices. The shipped runs of the comparisons of the paper's tricks (from
`off_route_shape` to `velocity` below) were scored on the test stream, before there was a
validation stream, and their agents are not shipped; the summary marks their rows `test`
until they are trained again (`published` does not count a run scored on another stream as
finished, so `ablate` trains them anew). The studies' runs (`perception`, `sac_entropy`,
`ddqn_empty`, `ddqn_dense`) are scored on the validation stream from the start.

Comparisons (SAC unless said):
- `off_route_shape`: r_o discrete (the paper's) against linear and quadratic in the distance;
- `speed_fold`: r_v folded above the 5 m/s limit (the paper's) against r_v = the speed along the route, unfolded;
- `steering_penalty`: r_alpha = -0.5 alpha^2 (the paper's penalty, printed there as 0.5 alpha^2)
  against none;
- `frame_skip`: k = 4 (the paper's) against 1 and 10. The episode keeps its 200 s (500
  decisions x 4 ticks x 0.1 s at k = 4; 2000 decisions at k = 1, 200 at k = 10); the budget
  is counted in decisions, i.e. gradient updates, as in all comparisons;
- `ddqn_exploration`: DDQN's Q-weighted random draw (the paper's) against uniform epsilon-greedy;
- `ddqn_stability`: DDQN regressing Q with the Huber loss and the gradient's norm clipped to
  10 (DQN's error clipping, Mnih et al. 2015; our default; the paper writes its loss without
  a square) against the plain squared TD error. The squared error's Q values diverged after
  about 50k decisions in our first reproduction, so this one needs a longer budget than the
  default (`--steps 100000`);
- `ddqn_dense`: DDQN on dense traffic and the paper-budget VAE for 200 000 decisions, scored
  on the validation stream: the paper-faithful settings (the Q-weighted draw's temperature
  kappa 1, gamma 0.95, our default: the paper gives no discount) against the setting the
  `ddqn_empty` study kept on the empty roundabout (kappa 0.2), and against that with gamma
  0.99 (the two discounts parted from about 100k decisions on in the reproduction's first
  runs, the README's results, DDQN). A study, whose choice the plan's DDQN runs on dense
  traffic take, so that they run a combination scored on dense traffic (`ddqn_empty`'s
  kappa was chosen without other cars); `test_ddqn_dense_builds_on_the_empty_study_s_choice`
  checks that its variants carry `ddqn_empty`'s choice;
- `td3_exploration`: TD3's noise schedule (paper eq. 17) against constant Gaussian noise;
- `velocity`: the bird-view with the history only (the paper's) against boxes stretched by
  each vehicle's speed (`velocity_horizon` = 1 s, see drlurban.perception.birdview), with its own VAE
  trained the same way as the shipped one (data/vae-velocity/README.md);
- `perception`: motion in the state, on the VAEs trained at the paper's budget (100 epochs at
  lr 1e-4: data/vae-paper/, data/vae-velocity-paper/), SAC for 200 000 decisions: the paper's
  state (the 64-d latent) against the velocity-aware bird-view with its own VAE, and against
  the latent with the ego's speed, its steering and the latent's change since the previous
  decision appended (observation_config.motion, drlurban.vae.latent). Its variants carry
  their own budget (`Variant.steps`); `--steps` overrides every variant's;
- `ddqn_empty`: why DDQN leaves the road after the second exit of the empty roundabout, one
  candidate cause a variant, each changing one setting the paper leaves open (100 000
  decisions): three steering levels against seven (-0.3 to 0.3 rad in steps of 0.1; the ring
  needs about 0.21), the Q-weighted draw's temperature kappa 1 against 0.2, the rewards
  regressed at scale 1 against 0.1 (the Huber loss's quadratic zone), epsilon decaying over
  100 000 decisions against 30 000; on the paper-budget VAE, as the retrained agents will be.
  `choose` picks among them by the rule written there, on validation episodes only;
- `sac_entropy`: SAC's temperature, fixed at alpha = 0.2 against learned towards the entropy
  -dim(A) as SAC 2019 learns it (`learn_alpha`, drlurban.agents.sac), on the paper-budget
  VAE for 200 000 decisions; its fixed-alpha runs are the perception study's paper-state runs.

The reproduction plan (drlurban.experiments.reproduce) takes the choices of the studies
(`perception`, `ddqn_empty`, `sac_entropy`, `ddqn_dense`) for its rows; a row's runs on one
scenario take the studies run on that scenario where the row has any (DDQN: `ddqn_dense` on
dense traffic, `ddqn_empty` on the empty roundabout), else all its studies (`study_scenario`).

A variant's key is `<algo>-<name>`, or `<algo>-<scenario>-<name>` off the dense roundabout.

The summary (`ablation-table`) gives, per variant and stream, the mean share of evaluation
episodes reaching each checkpoint with its 95 % interval (the two-level bootstrap over seeds
and their episodes, drlurban.experiments.statistics; one seed: Wilson), the termination causes
(`ended_<cause>`, episodes) and the kinds of collision (`rear_end`, `side`, `hit_from_behind`); it is written to data/ablations/summary.csv and
summary.md. Variants are compared only on the same stream: a comparison appears once two of
its variants have finished runs scored on one stream.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from drlurban.experiments.jobs import Job, SettingsChanged
from drlurban.experiments.runners import add_backend_arguments, make_runner
from drlurban.sim.checks import positive_int
from drlurban.task.vocabulary import CHECKPOINTS, COLLISION_KINDS, TERMINATIONS
from drlurban.vae.model import PAPER_BUDGET_VELOCITY_WEIGHTS, PAPER_BUDGET_WEIGHTS

DEFAULT_STEPS = 20_000
DEFAULT_SEEDS = 3
RESULTS = Path("data/ablations")
VELOCITY_VAE = "data/vae-velocity/vae.pt"  # relative to the project's root (see drlurban.vae.model.resolve_weights)
PAPER_BUDGET_VAE = PAPER_BUDGET_WEIGHTS  # 100 epochs at lr 1e-4, the paper's budget
PAPER_BUDGET_VELOCITY_VAE = PAPER_BUDGET_VELOCITY_WEIGHTS
PERCEPTION_STEPS = 200_000
MOTION = ["speed", "steering", "latent_change"]


@dataclass(frozen=True)
class Variant:
    algo: str
    name: str  # "base": the paper's settings
    env_config: dict | None = None
    agent_config: dict | None = None
    needs: str | None = None  # a file the variant needs (relative to the project's root)
    steps: int | None = None  # its budget in decisions, where it is not DEFAULT_STEPS
    scenario: str = "dense"

    @property
    def key(self) -> str:
        return variant_key(self.algo, self.scenario, self.name)


def variant_key(algo: str, scenario: str, name: str) -> str:
    """How a variant is named in VARIANTS, COMPARISONS and the summary."""
    return f"{algo}-{name}" if scenario == "dense" else f"{algo}-{scenario}-{name}"


def _latent(birdview: dict, vae: str) -> dict:
    return {"observation_config": {"vae": vae, "birdview": birdview}}


DDQN_STUDY_STEPS = 100_000
DDQN_DENSE_STEPS = 200_000
STUDY_LATENT = {"observation_config": {"vae": PAPER_BUDGET_VAE}}  # the studies run on the paper-budget VAE
SAC_BASE = Variant("sac", "base")
VARIANTS = {v.key: v for v in [
    SAC_BASE,
    Variant("sac", "ro_linear", {"reward": {"off_route_shape": "linear"}}),
    Variant("sac", "ro_quadratic", {"reward": {"off_route_shape": "quadratic"}}),
    Variant("sac", "no_speed_fold", {"reward": {"speed_limit": None}}),
    Variant("sac", "no_steering_penalty", {"reward": {"steering_weight": 0.0}}),
    Variant("sac", "k1", {"frame_skip": 1, "max_steps": 2000}),
    Variant("sac", "k10", {"frame_skip": 10, "max_steps": 200}),
    Variant("sac", "velocity", _latent({"velocity_horizon": 1.0}, VELOCITY_VAE), needs=VELOCITY_VAE),
    Variant("sac", "vae_paper", {"observation_config": {"vae": PAPER_BUDGET_VAE}},
            needs=PAPER_BUDGET_VAE, steps=PERCEPTION_STEPS),
    Variant("sac", "vae_paper_velocity", _latent({"velocity_horizon": 1.0}, PAPER_BUDGET_VELOCITY_VAE),
            needs=PAPER_BUDGET_VELOCITY_VAE, steps=PERCEPTION_STEPS),
    Variant("sac", "vae_paper_motion", {"observation_config": {"vae": PAPER_BUDGET_VAE, "motion": MOTION}},
            needs=PAPER_BUDGET_VAE, steps=PERCEPTION_STEPS),
    Variant("sac", "vae_paper_alpha", {"observation_config": {"vae": PAPER_BUDGET_VAE}}, {"learn_alpha": True},
            needs=PAPER_BUDGET_VAE, steps=PERCEPTION_STEPS),
    Variant("ddqn", "base"),
    Variant("ddqn", "uniform", agent_config={"exploration": "uniform"}),
    Variant("ddqn", "mse", agent_config={"loss": "mse", "max_grad_norm": None}),
    Variant("ddqn", "vae_paper", STUDY_LATENT, needs=PAPER_BUDGET_VAE, steps=DDQN_DENSE_STEPS),
    Variant("ddqn", "vae_paper_kappa02", STUDY_LATENT, {"temperature": 0.2}, needs=PAPER_BUDGET_VAE,
            steps=DDQN_DENSE_STEPS),
    Variant("ddqn", "vae_paper_kappa02_gamma099", STUDY_LATENT, {"temperature": 0.2, "gamma": 0.99},
            needs=PAPER_BUDGET_VAE, steps=DDQN_DENSE_STEPS),
    *[Variant("ddqn", name, {**STUDY_LATENT, **env}, agent, needs=PAPER_BUDGET_VAE, steps=DDQN_STUDY_STEPS, scenario="empty")
      for name, env, agent in [("base", {}, None),
                               ("steer7", {"discrete_steering": [-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3]}, None),
                               ("kappa02", {}, {"temperature": 0.2}),
                               ("scale01", {}, {"reward_scale": 0.1}),
                               ("eps30k", {}, {"epsilon_decay_steps": 30_000})]],
    Variant("td3", "base"),
    Variant("td3", "gaussian", agent_config={"exploration": "gaussian"}),
]}

#: name -> (the question, the variants compared, the first being the paper's setting)
COMPARISONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "off_route_shape": ("r_o: discrete (paper) vs linear vs quadratic", ("sac-base", "sac-ro_linear", "sac-ro_quadratic")),
    "speed_fold": ("r_v folded above 5 m/s (paper) vs r_v = speed along the route", ("sac-base", "sac-no_speed_fold")),
    "steering_penalty": ("r_alpha = -0.5 alpha^2 (paper) vs none", ("sac-base", "sac-no_steering_penalty")),
    "frame_skip": ("frame skip k = 4 (paper) vs 1 vs 10", ("sac-base", "sac-k1", "sac-k10")),
    "ddqn_exploration": ("DDQN: Q-weighted draw (paper) vs uniform epsilon-greedy", ("ddqn-base", "ddqn-uniform")),
    "ddqn_stability": ("DDQN: Huber loss + gradient clip 10 (DQN's, ours) vs squared TD error", ("ddqn-base", "ddqn-mse")),
    "ddqn_dense": ("DDQN, dense traffic, paper-budget VAE, 200k decisions: the paper-faithful settings (kappa 1, "
                   "gamma 0.95: ours, the paper gives none) vs ddqn_empty's choice, kappa 0.2 vs that with gamma 0.99",
                   ("ddqn-vae_paper", "ddqn-vae_paper_kappa02", "ddqn-vae_paper_kappa02_gamma099")),
    "td3_exploration": ("TD3: noise schedule eq. 17 (paper) vs constant Gaussian", ("td3-base", "td3-gaussian")),
    "velocity": ("bird-view: history only (paper) vs speed-stretched boxes", ("sac-base", "sac-velocity")),
    "perception": ("paper-budget VAE, 200k decisions: the paper's state vs speed-stretched boxes vs "
                   "+ speed, steering and the latent's change",
                   ("sac-vae_paper", "sac-vae_paper_velocity", "sac-vae_paper_motion")),
    "sac_entropy": ("SAC, paper-budget VAE, 200k decisions: alpha fixed at 0.2 (ours; the paper's is a reward scale of 1) "
                    "vs learned towards the entropy -dim(A), as SAC 2019 learns it",
                    ("sac-vae_paper", "sac-vae_paper_alpha")),
    "ddqn_empty": ("DDQN, empty roundabout, 100k decisions: the paper-faithful settings vs 7 steering levels vs "
                   "kappa 0.2 vs rewards x 0.1 vs epsilon over 30k",
                   ("ddqn-empty-base", "ddqn-empty-steer7", "ddqn-empty-kappa02", "ddqn-empty-scale01",
                    "ddqn-empty-eps30k")),
}


def study_scenario(comparison: str) -> str:
    """The scenario a comparison's variants run on (each comparison runs on one)."""
    if comparison not in COMPARISONS:
        raise ValueError(f"unknown comparison {comparison!r}; accepted: {sorted(COMPARISONS)}")
    (scenario,) = {VARIANTS[v].scenario for v in COMPARISONS[comparison][1]}
    return scenario


def plan(steps: int | None = None, seeds: int = DEFAULT_SEEDS, only: str | None = None) -> list[Job]:
    """The jobs of the comparisons named in `only` (comma-separated comparisons, variants
    like "sac-k1" or job names; default all), each variant once, in the order above; each
    for `steps` decisions, or by default its variant's budget (`Variant.steps`, else
    DEFAULT_STEPS)."""
    names: list[str] = []
    for _, variants in COMPARISONS.values():
        names += [v for v in variants if v not in names]
    jobs = [_job(VARIANTS[v], seed, steps or VARIANTS[v].steps or DEFAULT_STEPS) for v in names for seed in range(seeds)]
    if only:
        wanted = {w.strip() for w in only.split(",") if w.strip()}
        unknown = wanted - set(COMPARISONS) - set(VARIANTS) - {j.name for j in jobs}
        if unknown:
            raise ValueError(f"unknown ablation(s) {sorted(unknown)}; accepted: comparisons {sorted(COMPARISONS)}, "
                             f"variants {sorted(VARIANTS)} or job names like {jobs[0].name!r}")
        chosen = {v for c in wanted & set(COMPARISONS) for v in COMPARISONS[c][1]} | (wanted & set(VARIANTS))
        jobs = [j for j in jobs if variant_key(j.algo, j.scenario, j.variant) in chosen or j.name in wanted]
    return jobs


def _job(variant: Variant, seed: int, steps: int) -> Job:
    return Job(variant.algo, variant.scenario, seed, steps, variant=variant.name, stream="validation",
               env_config=variant.env_config or {}, overrides=variant.agent_config or {})


def missing_inputs(jobs: list[Job]) -> list[str]:
    """Files some job needs that are not there (e.g. the velocity variant's VAE)."""
    from drlurban.vae.model import resolve_weights

    needed = {VARIANTS[variant_key(j.algo, j.scenario, j.variant)].needs for j in jobs} - {None}
    return sorted(n for n in needed if not resolve_weights(n).is_file())


# -- the summary ------------------------------------------------------------------------
def summary_table(results: Path = RESULTS) -> pd.DataFrame:
    """One row per comparison, stream and variant that has finished seeds, for the
    comparisons with at least two such variants on one stream (see the module's docstring);
    validation rows first. `stream`: the evaluation stream of the runs (a summary that names
    none was scored on the test stream)."""
    from drlurban.experiments.results_table import checkpoint_share, load_runs

    by_variant: dict[tuple[str, str], list[dict]] = {}
    for run in load_runs(results):
        job = run["summary"]["job"]
        key = (run["summary"].get("stream", "test"), variant_key(job["algo"], job["scenario"], job.get("variant") or "base"))
        by_variant.setdefault(key, []).append(run)
    rows = []
    for comparison, (question, variants) in COMPARISONS.items():
        for stream in ("validation", "test"):
            if sum(1 for v in variants if by_variant.get((stream, v))) < 2:
                continue  # nothing to compare on this stream yet
            rows += [_summary_row(comparison, stream, v, variants, by_variant[(stream, v)])
                     for v in variants if by_variant.get((stream, v))]
    return pd.DataFrame(rows)


def training_minutes(folder: Path) -> float:
    """A run's training wall-clock in minutes (`results_table.training_seconds`)."""
    from drlurban.experiments.results_table import training_seconds

    return training_seconds(Path(folder) / "progress.csv")[1] / 60


def _summary_row(comparison: str, stream: str, v: str, variants: tuple[str, ...], runs: list[dict]) -> dict:
    """The summary's row of variant `v` of `comparison`: its runs on `stream`, pooled."""
    from drlurban.experiments.results_table import checkpoint_share, ending_counts

    runs = sorted(runs, key=lambda r: r["summary"]["job"]["seed"])
    row = {"comparison": comparison, "stream": stream, "variant": v, "paper_setting": v == variants[0],
           "seeds": len(runs), "steps": sorted({r["summary"]["job"]["steps"] for r in runs}),
           "episodes": int(sum(len(r["checkpoints"]) for r in runs)),
           "seed_list": [int(r["summary"]["job"]["seed"]) for r in runs],
           "seed_goal": [float(np.mean(r["checkpoints"] >= len(CHECKPOINTS))) for r in runs],
           "train_minutes": [training_minutes(r["folder"]) for r in runs]}
    for k, name in enumerate(CHECKPOINTS, start=1):
        share, lo, hi = checkpoint_share([r["checkpoints"] for r in runs], k)
        row.update({name: share, f"{name}_low": lo, f"{name}_high": hi})
    row["return_mean"] = float(np.mean([r["summary"]["return_mean"] for r in runs]))
    causes, kinds = ending_counts([r["summary"] for r in runs])
    for cause in TERMINATIONS:
        row[f"ended_{cause}"] = causes[cause]
    for kind in COLLISION_KINDS:
        row[kind] = kinds[kind]
    row["rear_end_per_episode"] = row["rear_end"] / row["episodes"]
    return row


CHOICE_RULE = ("on the validation stream only, among the comparison's variants with all their seeds finished: "
               "the highest mean goal share; ties go to the higher share at the checkpoint before it (desired exit "
               "back to entrance), then to the paper's setting, then to the variant listed first")


def finished_variants(table: pd.DataFrame, comparison: str, seeds: int = DEFAULT_SEEDS) -> dict:
    """The rows of `table` (`summary_table()`'s) of the variants of `comparison` that have
    `seeds` finished seeds on the validation stream, all at the variant's budget, by variant."""
    if comparison not in COMPARISONS:
        raise ValueError(f"unknown comparison {comparison!r}; accepted: {sorted(COMPARISONS)}")
    rows = table[(table.get("comparison") == comparison) & (table.get("stream") == "validation")] if len(table) else table
    budget = {v: VARIANTS[v].steps or DEFAULT_STEPS for v in COMPARISONS[comparison][1]}  # another budget's runs are not its seeds
    return {r.variant: r for r in rows.itertuples() if r.seeds >= seeds and set(r.steps) == {budget[r.variant]}}


def choose(table: pd.DataFrame, comparison: str, seeds: int = DEFAULT_SEEDS) -> str | None:
    """The variant of `comparison` that the ablations keep, by CHOICE_RULE (written before
    any test episode of the choice is read): `table` is `summary_table()`'s. None while some
    variant has fewer than `seeds` finished seeds on the validation stream, all at its budget."""
    done = finished_variants(table, comparison, seeds)  # refuses an unknown comparison
    variants = COMPARISONS[comparison][1]
    if set(done) != set(variants):
        return None
    order = list(reversed(CHECKPOINTS))  # goal first, then desired exit back to entrance
    # A share is a mean of the seeds' shares, whose last bit depends on the seeds' order: shares
    # equal to 9 decimals are equal (a share of 50 episodes a seed moves in steps of 1 / (50 S)).
    return max(variants, key=lambda v: (*(round(getattr(done[v], c), 9) for c in order), v == variants[0],
                                        -variants.index(v)))


def format_summary(table: pd.DataFrame) -> str:
    """Markdown, one table per comparison and stream, one line per variant: each checkpoint
    "mean [95 % interval]", the termination causes and the rear-end collisions."""
    if table.empty:
        return "(no finished ablation runs)"
    out = []
    for (comparison, stream), group in table.groupby(["comparison", "stream"], sort=False):
        out += [f"### {comparison}: {COMPARISONS[comparison][0]} ({STREAM_NOTE[stream]})", "",
                "| variant | seeds | decisions | " + " | ".join(CHECKPOINTS)
                + " | return | collisions (rear-end) | off road | off route | time limit | training [min] |",
                "|---" * (9 + len(CHECKPOINTS)) + "|"]
        for _, r in group.iterrows():
            cells = [f"{r[n]:.0%} [{r[n + '_low']:.0%}, {r[n + '_high']:.0%}]" for n in CHECKPOINTS]
            label = r["variant"] + (" (paper)" if r["paper_setting"] else "")
            steps = ", ".join(f"{s:,}" for s in r["steps"])
            out.append(f"| {label} | {r['seeds']} | {steps} | " + " | ".join(cells)
                       + f" | {r['return_mean']:.0f} | {r['ended_collision']} ({r['rear_end']}) | {r['ended_off_road']} | {r['ended_off_route']}"
                       f" | {r['ended_time_limit']} | {_minutes(r['train_minutes'])} |")
        out.append("")
    return "\n".join(out)


def _minutes(minutes: list[float]) -> str:
    """A variant's runs' training wall-clock: "12" for one run, "12 to 20" for several."""
    low, high = round(min(minutes)), round(max(minutes))
    return f"{low}" if low == high else f"{low} to {high}"


def format_choices(table: pd.DataFrame) -> str:
    """Markdown: for each comparison scored on the validation stream, the variant `choose`
    keeps (or what it still waits for), and each variant's goal share seed by seed: the
    pooled share's interval does not say whether a variant wins on every seed or on a few."""
    rows = table[table["stream"] == "validation"] if len(table) else table
    out = ["## Choices", "", f"Made on the validation stream by `ablations.choose`, by a rule written before the runs: {CHOICE_RULE}.", ""]
    if rows.empty:
        return "\n".join(out + ["(no comparison scored on the validation stream yet)", ""])
    for comparison, group in rows.groupby("comparison", sort=False):
        chosen = choose(table, comparison)
        if chosen:
            verdict = f"keeps **{chosen}**" + (" (the paper's setting)" if chosen == COMPARISONS[comparison][1][0] else "")
        else:
            done = finished_variants(table, comparison)
            short = [v for v in COMPARISONS[comparison][1] if v not in done]
            verdict = (f"no choice yet: {', '.join(short)} lack{'s' if len(short) == 1 else ''} finished seeds at "
                       f"{'its' if len(short) == 1 else 'their'} budget (each variant needs {DEFAULT_SEEDS})")
        out.append(f"- **{comparison}** {verdict}. Goal share by seed:")
        for _, r in group.iterrows():
            seeds = ", ".join(f"s{s} {g:.0%}" for s, g in zip(r["seed_list"], r["seed_goal"]))
            out.append(f"  - {r['variant']}: {seeds}")
    return "\n".join(out + [""])


STREAM_NOTE = {"validation": "validation episodes",
               "test": "test episodes: scored before the validation stream existed; to be trained again"}


def write_summary(results: Path = RESULTS) -> pd.DataFrame:
    """Writes summary.csv and summary.md from the finished runs under `results`, each file
    replaced in one step (a reader never meets a half-written one), and returns the table."""
    from drlurban.agents.run_folder import write_file_atomically

    table = summary_table(results)
    if not table.empty:
        flat = table.assign(**{c: table[c].map(lambda s: ";".join(map(str, s))) for c in ("steps", "seed_list")},
                            seed_goal=table["seed_goal"].map(lambda s: ";".join(f"{g:.4f}" for g in s)),
                            train_minutes=table["train_minutes"].map(lambda s: ";".join(f"{m:.1f}" for m in s)))
        write_file_atomically(Path(results) / "summary.csv", flat.to_csv(index=False, float_format="%.4f").encode())
        header = ("# Ablations: summary\n\nWritten by `python -m drlurban ablation-table` from the runs in this folder "
                  "(commands and budgets: README.md). Shares of 50 evaluation episodes a seed reaching each "
                  "checkpoint: mean over seeds [95 % interval: a two-level bootstrap, seeds and then the episodes "
                  "within each seed; one seed: Wilson]. Each comparison names the stream its episodes come from: "
                  "`validation` (the ablations' stream), or `test` for the runs scored on the success table's "
                  "episodes before the validation stream existed, kept until they are trained again "
                  "(README.md says how). `training [min]`: each run's training wall-clock, lowest to highest over "
                  "the seeds (its progress.csv's last `wall_time`, with another run sharing the 2 cores).\n\n")
        text = header + format_summary(table) + "\n" + format_choices(table) + "\n" + _findings(Path(results) / "summary.csv")
        write_file_atomically(Path(results) / "summary.md", text.encode())
    return table


def _findings(summary_csv: Path) -> str:
    """The summary's findings in words (drlurban.experiments.findings), read back from the CSV
    just written: which streams, and each variant against the paper's setting."""
    from drlurban.experiments.findings import ablation_findings, ablation_sentences, read_ablation_summary, stream_sentences

    summary = read_ablation_summary(summary_csv)
    blocks = ablation_sentences(ablation_findings(summary))
    return ("## Findings\n\nWritten from the table above by the same command "
            "(`drlurban/experiments/findings.py`; notebook 08 prints the same): which variant is ahead at "
            "each checkpoint and whether the two 95 % intervals overlap. Overlapping intervals do not show a "
            "difference.\n\n" + "\n".join(stream_sentences(summary)) + "\n\n```\n" + "\n\n".join(blocks) + "\n```\n")


# -- command line -----------------------------------------------------------------------
def add_parsers(commands) -> None:
    p = commands.add_parser("ablate", help="train and evaluate the ablations, then print their summary")
    p.add_argument("--steps", type=positive_int, default=None,
                   help=f"decisions per run, for every variant (default {DEFAULT_STEPS:,}; the studies their own: perception "
                        f"and sac_entropy {PERCEPTION_STEPS:,}, ddqn_empty {DDQN_STUDY_STEPS:,}, ddqn_dense "
                        f"{DDQN_DENSE_STEPS:,})")
    p.add_argument("--seeds", type=positive_int, default=DEFAULT_SEEDS, help=f"seeds per variant (default {DEFAULT_SEEDS})")
    p.add_argument("--only", default=None, help="comma-separated comparisons, variants (e.g. sac-k1) or job names")
    add_backend_arguments(p)
    p.add_argument("--results", type=Path, default=RESULTS, help=f"default {RESULTS}")
    p.add_argument("--work", type=Path, default=Path("runs/ablations"), help="runs in progress (default runs/ablations)")
    p.add_argument("--status", action="store_true",
                   help="train nothing: print each run's state (published, in progress, not started), the training "
                        "hours so far and an estimate of the training and scoring to go")
    p.set_defaults(func=_ablate)

    p = commands.add_parser("ablation-table", help="summarise finished ablation runs (writes summary.csv/.md)")
    p.add_argument("--results", type=Path, default=RESULTS)
    p.set_defaults(func=_table)


def _ablate(args) -> int:
    try:
        jobs = plan(args.steps, args.seeds, args.only)
    except ValueError as error:
        raise SystemExit(str(error)) from error
    if args.status:
        from drlurban.experiments.sweep_status import format_status, sweep_status

        # a pace from the studies' own runs, else from the shipped runs of the same budget
        print(format_status(*sweep_status(jobs, args.results, args.work, (Path("data/results"),), workers=args.workers)))
        return 0
    runner = make_runner(args.backend, args.workers, args.address)
    missing = missing_inputs(jobs)
    if missing:
        raise SystemExit(f"missing {missing}: the velocity and perception variants need their own VAEs; make them with "
                         "the commands in data/vae-velocity/README.md and data/vae/README.md, or leave the variants out (--only)")
    try:
        outcomes = runner.run(jobs, args.results, args.work)
    except SettingsChanged as error:
        raise SystemExit(str(error)) from error
    print(format_summary(write_summary(args.results)))
    return 1 if any(isinstance(o, Exception) for o in outcomes.values()) else 0


def _table(args) -> int:
    print(format_summary(write_summary(args.results)))
    return 0

