"""Where a sweep's jobs run: `make_runner` gives the runner the command lines ask for (local
processes, or Ray tasks on a cluster), and `add_backend_arguments` adds the options that
choose it (--backend, --workers, --address) to `reproduce` and `ablate` alike."""

from __future__ import annotations

from drlurban.experiments.local_runner import LocalRunner
from drlurban.sim.checks import positive_int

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
