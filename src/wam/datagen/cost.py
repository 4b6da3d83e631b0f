"""What a generation run costs: measured scaling points, the model fitted to them, its prediction.

A point is one generation run with K worker processes (``wam bench minslope --workers 1,2,...``):
the wall time of generation (the pool's start is measured apart), the scoops, the CPU seconds per
scoop of the workers (simulate, policy, convert, check) and of the single writer (write). The model
that the points fit::

    rate(K, H) = e * min(H * min(K, cores) / c_w, 1 / c_s)     scoops/s
    T(N, K, H) = t_0 + N / rate(K, H)                          s

``c_w`` and ``c_s`` are the workers' and the writer's CPU seconds per scoop (scoop-weighted means over
the points); a worker is one process on one core, so workers beyond the host's cores add nothing;
``H`` hosts (a Dask cluster) multiply the workers but not the writer, which is one process on the
client. ``e`` is the share of that ideal rate the measured runs reached (their mean: it holds the
pool's overheads and the host's other load); ``t_0`` the pool's start. The model holds for hosts
like the one measured (the CPU time a scoop costs is the host's), and a cluster's network transfer
of finished episodes to the client is not in it.
"""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from wam.errors import InputError

__all__ = ["CostModel", "ScalingPoint", "fit_cost_model", "load_record", "machine", "plot_scaling",
           "write_record"]

WORKER_STAGES = ("simulate", "policy", "convert", "check")
WRITER_STAGES = ("write",)


@dataclass(frozen=True)
class ScalingPoint:
    """One measured run: ``workers`` processes made ``scoops`` in ``seconds`` of generation.

    Attributes:
        workers: K, worker processes.
        scoops: Scoops generated.
        seconds: Wall time of generation [s] (the workers' start excluded).
        start_s: Wall time of the workers' start and stop [s].
        cpu_s: CPU seconds by stage (workers: simulate, policy, convert, check; writer: write).
        load_average: The host's one-minute load average after the run.
    """

    workers: int
    scoops: int
    seconds: float
    start_s: float
    cpu_s: Mapping[str, float]
    load_average: float

    @property
    def rate(self) -> float:
        """Scoops per second."""
        return self.scoops / self.seconds


@dataclass(frozen=True)
class CostModel:
    """The fitted model (see the module docstring).

    Attributes:
        worker_cpu_s: c_w, workers' CPU seconds per scoop.
        writer_cpu_s: c_s, the writer's CPU seconds per scoop.
        efficiency: e, measured share of the ideal rate.
        start_s: t_0, the pool's start [s].
        cores: Cores of the measured host.
    """

    worker_cpu_s: float
    writer_cpu_s: float
    efficiency: float
    start_s: float
    cores: int

    def ideal_rate(self, workers: int, *, hosts: int = 1, cores: int | None = None) -> float:
        """Scoops/s with no overheads: the workers' or the writer's limit, whichever is lower."""
        per_host = min(int(workers), int(cores or self.cores))
        return min(int(hosts) * per_host / self.worker_cpu_s, 1.0 / self.writer_cpu_s)

    def rate(self, workers: int, *, hosts: int = 1, cores: int | None = None) -> float:
        """Predicted scoops/s of ``workers`` processes on each of ``hosts`` hosts of ``cores`` cores."""
        return self.efficiency * self.ideal_rate(workers, hosts=hosts, cores=cores)

    def seconds(self, scoops: int, workers: int, *, hosts: int = 1, cores: int | None = None) -> float:
        """Predicted wall time [s] of a run of ``scoops``."""
        return self.start_s + int(scoops) / self.rate(workers, hosts=hosts, cores=cores)

    def writer_limit(self) -> float:
        """Scoops/s the single writer can take at most."""
        return 1.0 / self.writer_cpu_s


def fit_cost_model(points: Sequence[ScalingPoint], *, cores: int) -> CostModel:
    """Fit :class:`CostModel` to measured ``points`` of a host with ``cores`` cores."""
    if not points:
        raise InputError("the cost model needs at least one measured point")
    n = sum(p.scoops for p in points)
    if n == 0 or any(p.seconds <= 0 for p in points):
        raise InputError("the measured points hold no scoops or no time")
    worker = sum(sum(p.cpu_s.get(s, 0.0) for s in WORKER_STAGES) for p in points) / n
    writer = sum(sum(p.cpu_s.get(s, 0.0) for s in WRITER_STAGES) for p in points) / n
    if not (worker > 0 and writer > 0):
        raise InputError("the measured points carry no CPU time per stage")
    ideal = CostModel(worker, writer, 1.0, 0.0, int(cores))
    efficiency = sum(p.rate / ideal.ideal_rate(p.workers) for p in points) / len(points)
    start = sum(p.start_s for p in points) / len(points)
    return CostModel(worker, writer, efficiency, start, int(cores))


def machine() -> dict:
    """The host a measurement ran on: CPU model, cores, load average."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = list(os.getloadavg()) if hasattr(os, "getloadavg") else []
    return {"cpu": cpu, "cores": os.cpu_count() or 1, "load_average": [round(x, 2) for x in load]}


def write_record(path: str | os.PathLike, *, points: Sequence[ScalingPoint], host: Mapping,
                 settings: Mapping) -> None:
    """Write measured points, the host and the run settings as JSON (``wam bench cost`` reads it)."""
    from wam.schemas.atomic_store import atomic_write_text

    doc = {"machine": dict(host), "settings": dict(settings), "points": [asdict(p) for p in points]}
    atomic_write_text(Path(path), json.dumps(doc, indent=2) + "\n")


def load_record(path: str | os.PathLike) -> tuple[list[ScalingPoint], dict, dict]:
    """(points, machine, settings) of a record written by :func:`write_record`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        points = [ScalingPoint(**p) for p in doc["points"]]
        return points, dict(doc["machine"]), dict(doc.get("settings", {}))
    except FileNotFoundError:
        raise InputError(f"{path}: no such scaling record (wam bench minslope --record writes one)") from None
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise InputError(f"{path}: not a scaling record of wam bench minslope ({err})") from None


def plot_scaling(path: str | os.PathLike, points: Sequence[ScalingPoint], model: CostModel, *,
                 title: str) -> None:
    """Scoops/s against workers: the measured points, the fitted model and linear scaling."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ks = sorted({p.workers for p in points})
    grid = list(range(1, max(ks) + 1))
    fig, ax = plt.subplots(figsize=(5.2, 3.6), dpi=120)
    base = min(points, key=lambda p: p.workers)
    linear = [base.rate * k / base.workers for k in grid]
    ax.plot(grid, linear, ":", color="0.5", label="linear from the first point")
    ax.plot(grid, [model.rate(k) for k in grid], "-", color="C0", label="fitted model")
    ax.plot([p.workers for p in points], [p.rate for p in points], "o", color="C3", label="measured")
    ax.set_xlabel("worker processes K")
    ax.set_ylabel("scoops / s")
    ax.set_xticks(grid)
    ax.set_ylim(bottom=0)
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
