"""The local backend of a sweep: each job in its own process, `workers` at a time.

A process a job, so that a process that dies is known by its job: its failure is reported
with the job's log, and the job is tried once more, resuming from its checkpoint.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import signal
import sys
import threading
from pathlib import Path

from drlurban.experiments.jobs import ATTEMPTS, Job, RunFailed, check_settings, publish, published, split_published, train_and_evaluate
from drlurban.experiments.run_log import failure_reason, log_path, log_tail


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
        outcomes, todo = split_published(jobs, results, work)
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

    if published(job, results) is not None:  # published meanwhile (another sweep had the job too)
        return
    try:
        publish(job.name, train_and_evaluate(job, work, attempt=attempt, report=report), results)
    except Exception:  # in the run's log; the runner reports it
        sys.exit(1)
