"""The sweep on Ray: `python -m drlurban reproduce --backend ray [--address ADDR]`.

Each job is a Ray task that declares one CPU (it trains with one torch thread). The task
trains and evaluates in the work folder of the machine it runs on, where its checkpoints
and log stay (a retry on that machine resumes from them), and returns its result files to
the driver, which publishes them under the results folder as the local backend does: the
results need no shared filesystem. Each log line of a task (its attempt, a line per
evaluation, its end) goes through a queue to the driver, which prints it. A task that
fails, or whose worker dies, is reported with the tail of its log and submitted once more.

Every machine of the cluster needs drlurban (the same commit, e.g. `pip install -e .[ray]`
in a checkout) with the same Python and Ray versions, and write access to the work
folder's absolute path (the driver's `--work`, resolved on the driver).
"""

from __future__ import annotations

import collections
import os
from pathlib import Path

from drlurban.experiments.jobs import ATTEMPTS, Job, RunFailed, check_settings, command_line, publish, split_published, train_and_evaluate
from drlurban.experiments.run_log import LOG_TAIL, log_path, log_tail
from drlurban.sim.numpy_loops import VARIABLE

RAY_MISSING = "the ray backend needs Ray: pip install -e '.[ray]' in the project's checkout (its pinned version)"


class RayRunner:
    """Runs jobs as Ray tasks (one CPU each) on the cluster at `address` or, without one,
    on a local Ray instance of `workers` CPUs started for the sweep. If this process is
    already connected to Ray (`ray.init` before `run`), that connection is used and left open."""

    def __init__(self, workers: int = 2, address: str | None = None):
        try:
            import ray  # noqa: F401
        except ImportError as error:
            raise ImportError(RAY_MISSING) from error
        self.workers, self.address = workers, address

    def run(self, jobs: list[Job], results: Path, work: Path) -> dict[str, dict | Exception]:
        import ray
        from ray.util.queue import Queue

        results, work = Path(results), Path(work).absolute()
        check_settings(jobs, results, work)
        outcomes: dict[str, dict | Exception]
        outcomes, todo = split_published(jobs, results, work)
        if not todo:
            return outcomes
        started = not ray.is_initialized()
        if started and self.address:
            try:
                ray.init(address=self.address)
            except ConnectionError as error:
                raise SystemExit(f"no Ray cluster at --address {self.address}: {error}") from error
        elif started:
            ray.init(address="local", num_cpus=self.workers, include_dashboard=False)
        lines = Queue(actor_options={"num_cpus": 0})
        try:
            # Workers of a cluster do not inherit this process's environment: numpy's loops as here
            # (drlurban.sim.numpy_loops), before the worker imports numpy.
            loops = {VARIABLE: os.environ[VARIABLE]} if VARIABLE in os.environ else {}
            task = ray.remote(num_cpus=1, max_retries=0,  # one CPU: one torch thread; this runner retries
                              runtime_env={"env_vars": loops})(_ray_job)
            command = command_line()
            pending: dict = {}  # object ref -> (job, attempt)
            tails: dict[str, collections.deque] = collections.defaultdict(lambda: collections.deque(maxlen=LOG_TAIL))

            def submit(job: Job, attempt: int) -> None:
                ref = task.options(name=job.name).remote(job, str(work), command, attempt, lines)
                pending[ref] = (job, attempt)
                tails[job.name].clear()  # the lines of this attempt

            for job in todo:
                submit(job, 1)
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                for name, line in _drain(lines):  # a task's lines are all queued before it returns
                    print(f"{name}: {line}", flush=True)
                    tails[name].append(line)
                for ref in ready:
                    job, attempt = pending.pop(ref)
                    try:
                        answer = ray.get(ref)
                    except ray.exceptions.RayError as error:  # the worker or its machine died, or the task could not start
                        answer = {"error": _first_line(error), "log": list(tails[job.name])}
                    if "files" in answer:
                        outcomes[job.name] = publish(job.name, answer["files"], results)
                        print(f"{job.name}: published in {results / job.name}", flush=True)
                        continue
                    where = f"{answer['host']}:" if "host" in answer else "on the machine that ran it: "
                    failure = RunFailed(job.name, attempt, answer["error"], where + str(log_path(job, work)), answer["log"])
                    print(failure, flush=True)
                    if attempt < ATTEMPTS:
                        submit(job, attempt + 1)
                    else:
                        outcomes[job.name] = failure
        finally:
            lines.shutdown()
            if started:
                ray.shutdown()
        return outcomes


def _ray_job(job: Job, work: str, command: str | None, attempt: int, lines) -> dict:
    """The task: the job's result files, or its error and the tail of its log."""
    import socket

    def report(line: str) -> None:
        try:
            lines.put((job.name, line))
        except Exception:  # the progress display never stops a run
            pass

    try:
        return {"files": train_and_evaluate(job, Path(work), command=command, attempt=attempt, report=report)}
    except Exception as error:
        return {"error": repr(error), "host": socket.gethostname(), "log": log_tail(log_path(job, Path(work)))}


def _drain(queue) -> list:
    size = queue.qsize()
    return queue.get_nowait_batch(size) if size else []


def _first_line(error: Exception) -> str:
    text = str(error).strip()
    return f"{type(error).__name__}: {text.splitlines()[0] if text else ''}"
