"""`reproduce --status` and `ablate --status`: where a sweep stands, from its files alone."""

import json
from pathlib import Path

import pandas as pd
import pytest

from drlurban.__main__ import main
from drlurban.experiments import reproduce
from drlurban.experiments.jobs import Job
from drlurban.experiments.sweep_status import job_status, pace, sweep_status

STEPS = 1000


def curve(folder: Path, steps: int, seconds: float) -> None:
    """A learning curve whose last row is at `steps` decisions and `seconds` of training."""
    folder.mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"step": [steps // 2, steps], "wall_time": [seconds / 2, seconds]}).to_csv(folder / "progress.csv", index=False)


def publish_fake(results: Path, job: Job, seconds: float) -> None:
    curve(results / job.name, job.steps, seconds)
    (results / job.name / "summary.json").write_text(json.dumps({"job": {"algo": job.algo, "scenario": job.scenario,
                                                                           "seed": job.seed, "steps": job.steps},
                                                                  "stream": job.stream}))


def in_progress(work: Path, job: Job, step: int, seconds: float) -> None:
    """A run folder committed at `step` after `seconds`, whose curve has one row more (written
    before a kill stopped the checkpoint after it): a resume goes on from `step`."""
    folder = work / job.name
    folder.mkdir(parents=True)
    pd.DataFrame({"step": [step // 2, step, step + 50], "wall_time": [seconds / 2, seconds, seconds + 99.0]}).to_csv(
        folder / "progress.csv", index=False)
    (folder / "CHECKPOINT").write_text(f"step-{step:09d}-abcdef\n")


def test_each_job_is_published_in_progress_not_started_or_waiting_and_the_rest_is_estimated_at_the_finished_pace(tmp_path):
    """The published job counts its training hours and none to go; the one in progress its
    committed decision and its remaining decisions at the pace of the published runs of its
    algorithm, scenario and budget, or of the longest shorter budget where none has its own (a
    pace a decision); a group without a finished run is named, not guessed."""
    results, work = tmp_path / "results", tmp_path / "work"
    done, running, fresh, other, later = (Job("sac", "dense", 0, STEPS), Job("sac", "dense", 1, STEPS), Job("sac", "dense", 2, STEPS),
                                          Job("td3", "dense", 0, STEPS), Job("sac", "dense", 3, 2 * STEPS))
    publish_fake(results, done, 3600.0)  # 3.6 s a decision
    in_progress(work, running, 250, 1000.0)
    table, lines = sweep_status([done, running, fresh, other, later], results, work, waiting={fresh.name: "sac_entropy"})
    rows = table.set_index("name")
    assert list(rows.state) == ["published", "in progress", "waits for sac_entropy", "not started", "not started"]
    assert list(rows.decisions) == [STEPS, 250, 0, 0, 0]
    assert rows.train_hours.iloc[:2].tolist() == [1.0, pytest.approx(1000 / 3600)]
    assert rows.loc[done.name, "hours_to_go"] == 0.0
    assert rows.loc[running.name, "hours_to_go"] == pytest.approx(750 * 3.6 / 3600)
    assert rows.loc[fresh.name, "hours_to_go"] == pytest.approx(1.0)
    assert pd.isna(rows.loc[other.name, "hours_to_go"])  # no td3 run
    assert rows.loc[later.name, "hours_to_go"] == pytest.approx(2 * STEPS * 3.6 / 3600)  # no run of 2000: the 1000s' pace
    assert lines[0] == "1 of 5 jobs published, 1 in progress, 2 not started, 1 waits for sac_entropy"
    assert lines[2].startswith("to go: about 3.8 core-hours (about 1.9 hours with 2 runs at a time): training 3.8 (some not "
                               "counted), scoring 0.0 (some not counted)")
    assert (f"  sac on dense, 2,000 decisions: training 3.6000 s a decision (1 run of {results}, of 1,000 decisions)"
            in "\n".join(lines))
    assert ("  td3 on dense, 1,000 decisions: training not counted (no finished run of that budget or a shorter one); "
            "scoring not counted" in "\n".join(lines))


def test_a_published_run_of_another_budget_or_stream_is_not_counted_as_the_jobs(tmp_path):
    results, work = tmp_path / "results", tmp_path / "work"
    job = Job("sac", "dense", 0, STEPS)
    publish_fake(results, Job("sac", "dense", 0, STEPS // 2), 100.0)
    assert job_status([job], results, work).state.tolist() == ["not started"]
    publish_fake(results, job, 100.0)
    assert job_status([job], results, work).state.tolist() == ["published"]
    assert job_status([Job("sac", "dense", 0, STEPS, stream="validation")], results, work).state.tolist() == ["not started"]


def test_the_pace_pools_a_groups_runs_and_the_sweeps_own_runs_come_before_the_reference(tmp_path):
    own, reference = tmp_path / "own", tmp_path / "reference"
    publish_fake(own, Job("sac", "dense", 0, STEPS), 1000.0)
    publish_fake(own, Job("sac", "dense", 1, STEPS), 3000.0)
    publish_fake(reference, Job("sac", "dense", 0, STEPS), 100.0)
    publish_fake(reference, Job("td3", "empty", 0, STEPS), 500.0)
    assert pace([own]) == {("sac", "dense", STEPS): (2.0, 2)}
    table, lines = sweep_status([Job("sac", "dense", 2, STEPS), Job("td3", "empty", 1, STEPS)], own, tmp_path / "work",
                                reference=(reference,))
    assert table.hours_to_go.tolist() == [pytest.approx(2000 / 3600), pytest.approx(500 / 3600)]
    assert any(f"td3 on empty, 1,000 decisions: training 0.5000 s a decision (1 run of {reference})" in line for line in lines)


def test_reproduce_status_trains_nothing_and_lists_the_rows_waiting_for_their_study(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(reproduce, "study_choices", lambda results=None: {"sac_entropy": None, "ddqn_empty": None, "perception": None})
    monkeypatch.setattr(reproduce, "make_runner", lambda *args: pytest.fail("--status must not start a runner"))
    main(["reproduce", "--status", "--only", "sac,td3", "--seeds", "2", "--results", str(tmp_path / "results"),
          "--work", str(tmp_path / "work"), "--ablations", str(tmp_path)])
    out = capsys.readouterr().out
    assert "0 of 8 jobs published, 0 in progress, 4 not started, 4 waits for sac_entropy" in out
    assert "sac-dense-s1 waits for sac_entropy" in " ".join(out.split()) and "td3-empty-s0 not started" in " ".join(out.split())
    assert not (tmp_path / "work").exists() and not (tmp_path / "results").exists()
    # and what `reproduce` runs before them: the study's own runs (its runs in progress in runs/ablations)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "ablations" / "sac-dense-vae_paper_alpha-s1").mkdir(parents=True)
    (tmp_path / "runs" / "ablations" / "sac-dense-vae_paper_alpha-s1" / "CHECKPOINT").write_text("step-000060000-abc123\n")
    main(["reproduce", "--status", "--only", "sac", "--ablations", str(tmp_path)])
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("before the rows that wait, the studies' runs (`python -m drlurban ablate --status --only "
                           "sac_entropy` lists them): 0 of 6 jobs published, 1 in progress, 5 not started; ")


def test_ablate_status_reads_the_studies_runs(tmp_path, capsys):
    main(["ablate", "--status", "--only", "ddqn_empty", "--results", str(tmp_path / "results"), "--work", str(tmp_path / "work")])
    out = capsys.readouterr().out
    assert "0 of 15 jobs published, 0 in progress, 15 not started" in out
    assert "to go: not estimated, no finished run measures these jobs' groups:" in out  # not "about 0.0 core-hours"


def test_the_scoring_to_go_counts_the_episodes_each_job_will_drive_at_the_measured_pace(tmp_path):
    """A plan job scores each agent saved in its last half (and the last one) on its validation
    episodes, then the selected and the last agent on its test episodes; a study's job its last
    agent only. The pace of an episode comes from the summaries that record `score_seconds`."""
    from drlurban.experiments.sweep_status import episodes_to_score, episodes_scored

    plan_job = Job("sac", "dense", 0, 200_000, episodes=100)  # agents every 20k: 100k to 200k, 6 candidates
    assert episodes_to_score(plan_job) == 6 * 50 + 2 * 100
    assert episodes_to_score(Job("sac", "dense", 0, 200_000, stream="validation")) == 50
    assert episodes_to_score(Job("sac", "dense", 0, 2_000, episodes=5)) == 5  # no agent saved: the last one only
    selected = {"episodes": 100, "job": {"steps": 200_000}, "last": {"episodes": 100},
                "selection": {"selected_step": 160_000, "episodes": 50, "candidates": [{}] * 6}}
    assert episodes_scored(selected) == 500
    assert episodes_scored({**selected, "selection": {**selected["selection"], "selected_step": 200_000}}) == 400

    results = tmp_path / "results"
    done, waiting = Job("sac", "dense", 0, STEPS), Job("sac", "dense", 1, STEPS)
    publish_fake(results, done, 3600.0)
    summary = json.loads((results / done.name / "summary.json").read_text())
    (results / done.name / "summary.json").write_text(json.dumps({**summary, "episodes": 50, "score_seconds": 100.0}))
    table, lines = sweep_status([done, waiting], results, tmp_path / "work")
    assert table.score_hours.tolist() == [0.0, pytest.approx(100.0 / 3600)]  # 50 episodes at 2 s
    assert "scoring 2.00 s an episode (1 run of" in "\n".join(lines)
