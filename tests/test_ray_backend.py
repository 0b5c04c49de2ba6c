"""The sweep on Ray (`--backend ray`), on a local Ray instance of two CPUs started here: the
same result files as the local backend for the same seeds, finished runs not run again, a
killed worker's run resumed on a second attempt, a failing run reported and tried once more."""

import os
import shutil
import tempfile

import pytest
from sweeps import KillAtFirstCheckpoint, assert_same_results, tiny_job

from drlurban.experiments.ray_backend import RayRunner
from drlurban.experiments.jobs import RunFailed
from drlurban.experiments.local_runner import LocalRunner
from drlurban.experiments.results_table import load_runs, success_table

ray = pytest.importorskip("ray", reason="the Ray backend needs Ray: pip install -e '.[ray]' (CI installs it)")

JOBS = [tiny_job("sac", 0), tiny_job("ddqn", 1)]


@pytest.fixture(scope="module")
def ray_instance():
    """Two CPUs, in a folder of its own (short: Ray's socket paths are limited to 107 characters)."""
    folder = tempfile.mkdtemp(prefix="drlurban-ray-")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, _temp_dir=folder)
    yield
    ray.shutdown()
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def local_results(tmp_path_factory):
    """The same sweep on the local backend."""
    root = tmp_path_factory.mktemp("local")
    outcomes = LocalRunner(workers=2).run(JOBS, root / "results", root / "work")
    assert all(isinstance(o, dict) for o in outcomes.values()), outcomes
    return root / "results"


def test_ray_sweep_publishes_the_local_backends_files_and_skips_finished_runs(local_results, ray_instance, tmp_path, capsys):
    results = tmp_path / "results"
    outcomes = RayRunner().run(JOBS, results, tmp_path / "work")
    assert sorted(outcomes) == sorted(j.name for j in JOBS)
    for job in JOBS:
        assert_same_results(local_results / job.name, results / job.name)
    assert not list(results.glob(".*"))  # no staging folder left
    printed = capsys.readouterr().out
    assert "sac-empty-s0: step 150/300: eval return" in printed and "ddqn-empty-s1: published in" in printed
    assert success_table(load_runs(results), "empty").equals(success_table(load_runs(local_results), "empty"))
    stamps = {job.name: (results / job.name / "summary.json").stat().st_mtime_ns for job in JOBS}
    assert RayRunner().run(JOBS, results, tmp_path / "work") == outcomes
    assert "sac-empty-s0: already finished" in capsys.readouterr().out
    assert stamps == {job.name: (results / job.name / "summary.json").stat().st_mtime_ns for job in JOBS}


def test_a_killed_ray_worker_is_reported_and_its_run_resumed(local_results, ray_instance, tmp_path, capsys):
    job, work = JOBS[0], tmp_path / "work"
    killer = KillAtFirstCheckpoint(job, work)
    killer.start()
    outcomes = RayRunner().run([job], tmp_path / "results", work)
    killer.join()
    assert killer.killed is not None
    printed = capsys.readouterr().out
    assert f"FAILED {job.name} (attempt 1 of 2; trying it once more)" in printed
    assert f"{job.name}: resuming from the checkpoint at step 150" in printed
    assert isinstance(outcomes[job.name], dict)
    assert_same_results(local_results / job.name, tmp_path / "results" / job.name)  # as if never stopped


def test_a_failing_ray_run_is_reported_with_its_log_and_tried_once_more(ray_instance, tmp_path, capsys):
    job = tiny_job(overrides={"no_such_setting": 1})
    outcome = RayRunner().run([job], tmp_path / "results", tmp_path / "work")[job.name]
    assert isinstance(outcome, RunFailed) and outcome.attempt == 2 and "no_such_setting" in outcome.reason
    assert any("Traceback" in line for line in outcome.tail)
    printed = capsys.readouterr().out
    assert f"FAILED {job.name} (attempt 1 of 2; trying it once more)" in printed
    assert f"FAILED {job.name} (attempt 2 of 2; giving up)" in printed
    assert not (tmp_path / "results" / job.name).exists()
