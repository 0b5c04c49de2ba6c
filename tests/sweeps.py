"""Helpers of the sweep tests: tiny jobs, a thread that kills a run's process, and the
comparison of two published results."""

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import pandas as pd
import torch

from drlurban.experiments.jobs import Job
from drlurban.experiments.run_log import ATTEMPT_LINE, log_path

WALL_CLOCK_COLUMNS = ["wall_time", "sps"]  # of progress.csv
WALL_CLOCK_FIELDS = ["train_seconds_this_session", "score_seconds"]  # of summary.json


def tiny_job(algo: str = "sac", seed: int = 0, **changes) -> Job:
    """A few seconds of training: 300 decisions, evaluated at 150 and 300 (a checkpoint each)."""
    settings = dict(steps=300, observation="kinematic", eval_every=150, eval_steps=60, episodes=2,
                    overrides={"learning_starts": 100, "batch_size": 32})
    return Job(algo, "empty", seed, **{**settings, **changes})


class KillAtFirstCheckpoint(threading.Thread):
    """Kills (SIGKILL) the process running `job` as soon as its first checkpoint is committed
    (the run folder's CHECKPOINT pointer appears), mid-run; the process id is read from the
    run's log."""

    def __init__(self, job: Job, work: Path, timeout: float = 120.0):
        super().__init__(daemon=True)
        self.checkpoint, self.log = Path(work) / job.name / "CHECKPOINT", log_path(job, work)
        self.timeout, self.killed = timeout, None

    def run(self) -> None:
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            if self.checkpoint.is_file():
                starts = [line for line in self.log.read_text().splitlines() if ATTEMPT_LINE.search(line)]
                self.killed = int(re.search(r"\(pid (\d+)\)", starts[-1]).group(1))
                os.kill(self.killed, signal.SIGKILL)
                return
            time.sleep(0.01)


def assert_same_results(expected: Path, actual: Path) -> None:
    """The same published files, but for the wall-clock columns and fields."""
    assert sorted(p.name for p in actual.iterdir()) == sorted(p.name for p in expected.iterdir())
    for name in ("episodes.csv", "config.json"):
        assert (actual / name).read_bytes() == (expected / name).read_bytes(), name
    pd.testing.assert_frame_equal(pd.read_csv(actual / "progress.csv").drop(columns=WALL_CLOCK_COLUMNS),
                                  pd.read_csv(expected / "progress.csv").drop(columns=WALL_CLOCK_COLUMNS))
    summaries = [json.loads((folder / "summary.json").read_text()) for folder in (actual, expected)]
    for summary in summaries:
        for key in WALL_CLOCK_FIELDS:
            summary.pop(key)
    assert summaries[0] == summaries[1]
    models = [torch.load(folder / "model.pt", weights_only=True) for folder in (actual, expected)]
    assert models[0].keys() == models[1].keys()
    for key, value in models[0]["nets"].items():
        assert torch.equal(value, models[1]["nets"][key]), key
