"""A job of a sweep (algorithm x scenario x seed, with its settings), and what is done with it:
train it in a run folder (resuming from its checkpoint), score it, and publish its result
files. The runners (`local_runner`, `ray_backend`) execute jobs; `reproduce` and `ablations`
plan them.

A job's files are written into a staging folder and moved into place when complete, its
summary last, so a half-written job is never read as finished, and finished jobs are
skipped when the sweep is started again. A published run or a checkpoint made with other
settings than its job's (an agent's default changed since) is neither skipped nor trained
on: `check_settings` names the folders and settings, and moves or deletes nothing.

Which agent is published, and on which episodes it is scored (the streams of
`drlurban.task.vocabulary`). A run saves its agent every `agent_every` decisions. After
training, a job of the reproduction (`stream="test"`) scores the agents saved in the last half
of its training (at or after half its budget, the last agent included) on the validation
stream, `selection_episodes` episodes each, and publishes the best (`select_agent`: the
highest goal share; ties go to the higher share at the checkpoint before it, from the desired
exit back to the entrance, then to the later agent). That one agent is then scored on
`episodes` episodes of the test stream, and so is the last agent, beside it. A run that saved
no agent in its last half publishes its last agent. A job of the ablations (`stream="validation"`) publishes its last agent scored on the
validation stream: the ablations choose between settings, and choices are made there.

Results of a job `<algo>-<scenario>-s<seed>` under the results folder:
`progress.csv` (the learning curve), `episodes.csv` (one row per evaluation episode of the
published agent), `summary.json` (return, success at each checkpoint, termination causes,
wall-clock of the training and of the scoring, steps, the command, the stream and base seed of its episodes; after a selection,
`selection` with the validation scores of every candidate and `last` with the last agent's
test numbers), `last_episodes.csv` (the last agent's test episodes, after a selection),
`model.pt` (the published agent's weights) and `config.json` (the training settings).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from drlurban.experiments.run_log import RunLog, attempt_line, log_path
from drlurban.experiments.run_log import ProgressLines
from drlurban.task.vocabulary import CHECKPOINTS, ENV_ID, OBSERVATION_OF, env_kwargs_for, stream_base_seed

EVALUATION_EPISODES = 50
AGENT_EVERY = 20_000  # decisions between saved agents (the candidates of the selection)
SELECTION_RULE = ("the agents saved at or after half the budget (the last included), each scored on "
                  "the validation stream; the highest goal share, ties to the higher share at the checkpoint "
                  "before it (desired exit back to entrance), then to the later agent")


@dataclass(frozen=True)
class Job:
    algo: str
    scenario: str
    seed: int
    steps: int
    observation: str = ""
    eval_every: int = 5000
    eval_steps: int = 1000
    episodes: int = EVALUATION_EPISODES  # of the published agent (and the last one beside it)
    overrides: dict = field(default_factory=dict, hash=False, compare=False)  # the agent's config
    variant: str = ""  # names a changed setting (ablations); part of the job's name
    env_config: dict = field(default_factory=dict, hash=False, compare=False)  # the task's config
    stream: str = "test"  # the stream its published agent is scored on: "test" (after a selection) or "validation"
    agent_every: int = AGENT_EVERY
    selection_episodes: int = EVALUATION_EPISODES  # validation episodes of each candidate of a selection

    def __post_init__(self):
        if self.stream not in ("test", "validation"):
            raise ValueError(f"unknown evaluation stream {self.stream!r}; accepted: ['test', 'validation']")
        for name in ("episodes", "selection_episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")

    @property
    def name(self) -> str:
        middle = f"-{self.variant}" if self.variant else ""
        return f"{self.algo}-{self.scenario}{middle}-s{self.seed}"

    @property
    def obs(self) -> str:
        return self.observation or OBSERVATION_OF[self.algo]

    def env_kwargs(self) -> dict:
        """The keywords of the job's task env (gymnasium.make), as `train` makes them."""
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
    the folder holds no config.json.

    An agent setting the run does not record was added to the agent after the run, and a
    setting is only ever added with a default that keeps the agent as it was (DDQN's
    `reward_scale` 1.0, `n_step` 1): so an unrecorded setting reads as its default, and is a
    change only where the job asks for another value."""
    from drlurban.agents import make_config

    path = Path(run_folder) / "config.json"
    if not path.is_file():
        return []
    recorded, wanted = json.loads(path.read_text()), job.settings()
    defaults = {"config": json.loads(json.dumps(asdict(make_config(job.algo, None)))), "env_kwargs": {}}
    changes = []
    for part in ("config", "env_kwargs"):
        have, want = recorded.get(part, {}), wanted[part]
        for key in sorted(set(have) | set(want)):
            then = have.get(key, defaults[part].get(key, "(unset)"))
            if then != want.get(key, "(unset)"):
                changes.append(f"{part}.{key}: {have.get(key, '(unset)')!r} in the run, {want.get(key, '(unset)')!r} now")
    return changes


#: How a job's published agent was chosen and scored, as its summary.json records it: a run
#: published with other values is not the job's result, though its training may be.
SCORING = ("episodes", "selection_episodes", "agent_every")


def scoring_changes(job: Job, results: Path) -> list[str]:
    """How the scoring recorded in the summary.json of `job` published under `results`
    differs from the job's (SCORING), one line a setting ("job.episodes: 50 in the run, 100
    now"); empty where they agree, where a setting is not recorded (summaries from before it
    existed), or where no summary of the job's budget and stream is published (`published`).
    The selection's settings count only for a job that selects (the test stream)."""
    summary = published(job, results)
    if summary is None:
        return []
    names = SCORING if job.stream == "test" else ("episodes",)
    recorded = summary.get("job", {})
    return [f"job.{name}: {recorded[name]!r} in the run, {getattr(job, name)!r} now"
            for name in names if name in recorded and recorded[name] != getattr(job, name)]


def check_settings(jobs: list[Job], results: Path, work: Path) -> None:
    """Raises SettingsChanged, naming each folder and setting, if a job's published run or
    its run folder (checkpoints) was made with other settings than the job's, or the
    published run was scored otherwise (`scoring_changes`). Nothing is moved or deleted:
    the message says what to do."""
    problems = []
    for job in jobs:
        for folder, scoring in ((Path(results) / job.name, scoring_changes(job, results)), (Path(work) / job.name, [])):
            changes = settings_changes(job, folder) + scoring
            if changes:
                problems.append(f"{folder}: " + "; ".join(changes))
    if problems:
        raise SettingsChanged(
            "these runs were made with other settings than their jobs have now, so they can be neither "
            "skipped as finished nor trained on; move them away (or choose other --results / --work "
            "folders) to train the jobs anew:\n  " + "\n  ".join(problems))


ATTEMPTS = 2  # a run that fails, or whose worker dies, is tried once more
SUMMARY_STAGED = "summary.json.partial"  # a staged summary.json's name until the job is in place
STALE_STAGING = 3600.0  # [s] a staging folder this old was left by a killed publication (one takes seconds)


def published(job: Job, results: Path) -> dict | None:
    """The summary of `job` if it is published under `results` with the same budget and
    scored on the same stream (a summary that names none was scored on the test stream)."""
    path = Path(results) / job.name / "summary.json"
    if path.is_file():
        summary = json.loads(path.read_text())
        if summary["job"]["steps"] == job.steps and summary.get("stream", "test") == job.stream:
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

    from drlurban.agents.loop import train

    run_dir = Path(work) / job.name
    log = RunLog(log_path(job, work), report)
    log.write(attempt_line(attempt, ATTEMPTS))
    try:
        torch.set_num_threads(threads)
        env_kwargs = job.env_kwargs()
        start = time.time()
        trained = _trained_steps(run_dir)
        if trained > job.steps:
            raise SettingsChanged(f"{run_dir}: trained to step {trained}, beyond the job's budget of {job.steps}; "
                                  "move it away (or choose another --work folder) to train the job anew")
        if trained < job.steps:  # a run trained to its budget (stopped while evaluating) is only evaluated
            if trained:
                log.write(f"resuming from the checkpoint at step {trained}")
            with ProgressLines(run_dir / "progress.csv", job.steps, log):
                train(job.algo, ENV_ID, steps=job.steps, seed=job.seed, run_dir=run_dir,
                      env_kwargs=env_kwargs, config=job.overrides or None, eval_every=job.eval_every,
                      eval_steps=job.eval_steps, resume=trained > 0, overwrite=trained == 0, progress=progress,
                      agent_every=job.agent_every)
        train_seconds = time.time() - start
        scoring_started = time.time()
        files, summary = score_and_choose(job, run_dir, log)
        score_seconds = time.time() - scoring_started
        for name in ("progress.csv", "config.json"):
            files[name] = (run_dir / name).read_bytes()
        summary.update({
            "job": asdict(job),
            "train_seconds_this_session": round(train_seconds, 1),
            "score_seconds": round(score_seconds, 1),  # the selection's and the test's episodes
            "command": command if command is not None else command_line(),
        })
        files["summary.json"] = (json.dumps(summary, indent=2) + "\n").encode()
        log.write(f"done: return {summary['return_mean']:.2f}, goal reached in {_share(summary, 'goal')}")
        return files
    except Exception as error:
        log.write(f"failed: {error!r}", traceback.format_exc())
        raise


def score_and_choose(job: Job, run_dir: Path, log: RunLog) -> tuple[dict[str, bytes], dict]:
    """Scores the trained run `run_dir` of `job` as the module's docstring says: its result
    files (episodes.csv, model.pt, after a selection last_episodes.csv) and the start of its
    summary (the published agent's numbers, the stream and base seed of its episodes, and
    after a selection `selection` and `last`)."""
    from drlurban.agents import evaluate
    from drlurban.agents.run_folder import model_path, saved_agents

    env_kwargs = job.env_kwargs()

    def score(agent: Path, stream: str, csv_path: Path | None = None, episodes: int = job.episodes) -> dict:
        seed, number = stream_base_seed(stream, job.seed)
        outcome = evaluate(agent, ENV_ID, episodes=episodes, seed=seed, stream=number, env_kwargs=env_kwargs,
                           csv_path=csv_path)
        return {k: v for k, v in outcome.items() if k != "per_episode"}

    last = model_path(run_dir)  # the committed checkpoint's agent: model.pt may lag it after a kill
    seed, number = stream_base_seed(job.stream, job.seed)
    summary = {"stream": job.stream, "evaluation_seed": seed, "evaluation_stream": number}
    pool = candidates(saved_agents(run_dir), job.steps, last) if job.stream == "test" else []
    with tempfile.TemporaryDirectory() as tmp:
        episodes = Path(tmp) / "episodes.csv"
        if len(pool) < 2:  # nothing to choose between: the last agent is published
            log.write(f"evaluating the last agent on {job.episodes} {job.stream} episodes")
            summary = score(last, job.stream, episodes) | summary
            return {"episodes.csv": episodes.read_bytes(), "model.pt": last.read_bytes()}, summary
        log.write(f"scoring {len(pool)} saved agents on {job.selection_episodes} validation episodes each")
        step, scores = select_agent(pool, lambda agent: score(agent, "validation", episodes=job.selection_episodes))
        chosen = dict(pool)[step]
        log.write(f"selected the agent at step {step}; evaluating it and the last agent on {job.episodes} test episodes")
        tested = score(chosen, "test", episodes)
        files = {"episodes.csv": episodes.read_bytes(), "model.pt": chosen.read_bytes()}
        if step == job.steps:  # the last agent was selected: its test episodes are the same
            files["last_episodes.csv"], last_tested = files["episodes.csv"], tested
        else:
            last_tested = score(last, "test", Path(tmp) / "last_episodes.csv")
            files["last_episodes.csv"] = (Path(tmp) / "last_episodes.csv").read_bytes()
    summary = tested | summary
    validation_seed, validation_stream = stream_base_seed("validation", job.seed)
    summary["selection"] = {"rule": SELECTION_RULE, "stream": "validation", "evaluation_seed": validation_seed,
                            "evaluation_stream": validation_stream, "episodes": job.selection_episodes,
                            "selected_step": step, "candidates": scores}
    summary["last"] = {"step": job.steps, **last_tested}
    return files, summary


def candidates(saved: list[tuple[int, Path]], steps: int, last: Path) -> list[tuple[int, Path]]:
    """The agents a selection scores, (step, path) by step: those saved at or after half the
    budget `steps`, and the last agent `last` (model.pt) at `steps` unless one is saved there."""
    pool = [(step, Path(path)) for step, path in saved if 2 * step >= steps and step <= steps]
    if not any(step == steps for step, _ in pool):
        pool.append((steps, Path(last)))
    return sorted(pool, key=lambda c: c[0])


def selection_key(step: int, reach: dict) -> tuple:
    """What the selection maximises: the goal share, then the shares of the checkpoints before
    it from the desired exit back to the entrance, then the step (the later agent)."""
    return tuple(reach[name] for name in reversed(CHECKPOINTS)) + (step,)


def select_agent(pool: list[tuple[int, Path]], score) -> tuple[int, list[dict]]:
    """The step of the best agent of `pool` ((step, path) pairs) by `selection_key`, and every
    candidate's score, in the order of `pool`: {"step", "reach", "return_mean", ...}, where
    `score(path)` returns an evaluation summary with `reach` (each checkpoint's share)."""
    if not pool:
        raise ValueError("no agents to choose from")
    scores = [{"step": int(step), **score(path)} for step, path in pool]
    best = max(scores, key=lambda s: selection_key(s["step"], s["reach"]))
    return best["step"], scores


def publish(name: str, files: dict[str, bytes], results: Path) -> dict:
    """Writes a job's result files to `results/<name>` and returns its summary.

    A job counts as finished when its folder holds `summary.json` (the table and the
    skipping of finished jobs go by it). The files are written into a staging folder that
    replaces the published one in one rename; summary.json is renamed in last, so an
    interrupted publication is never read as finished.
    """
    results = Path(results)
    results.mkdir(parents=True, exist_ok=True)
    final = results / name
    for stale in list(results.glob(f".{name}.*.partial")) + list(results.glob(f".{name}.*.old")):
        if time.time() - stale.stat().st_mtime > STALE_STAGING:  # left by a killed publication
            shutil.rmtree(stale, ignore_errors=True)
    # A staging folder of this call's own: two processes publishing one job never write into each other's.
    staging = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=".partial", dir=results))
    os.chmod(staging, 0o755)  # a published folder as any other, not mkdtemp's private 0o700
    for filename, data in files.items():
        (staging / (SUMMARY_STAGED if filename == "summary.json" else filename)).write_bytes(data)
    old = None
    if final.exists():  # moved aside whole before the new one takes its place, deleted after
        old = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=".old", dir=results)) / name
        os.replace(final, old)
    os.replace(staging, final)
    os.replace(final / SUMMARY_STAGED, final / "summary.json")
    if old is not None:
        shutil.rmtree(old.parent)
    return json.loads(files["summary.json"])


def _trained_steps(run_dir: Path) -> int:
    """The step of a run folder's checkpoint (0 without one)."""
    from drlurban.agents.run_folder import committed_step

    return committed_step(run_dir)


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


def split_published(jobs: list[Job], results: Path, work: Path | None = None) -> tuple[dict[str, dict], list[Job]]:
    """The summaries of the jobs already published (each announced) and the jobs to run: with
    `work`, those whose run folder there has a checkpoint first (runs in progress are finished
    before new ones start, so that a lost machine loses as few decisions as it can), each
    group in the order given."""
    done, todo = {}, []
    for job in jobs:
        summary = published(job, results)
        if summary is None:
            todo.append(job)
        else:
            done[job.name] = summary
            print(f"{job.name}: already finished in {Path(results) / job.name}", flush=True)
    if work is not None:
        todo.sort(key=lambda job: _trained_steps(Path(work) / job.name) == 0)  # stable: in progress first
    return done, todo
