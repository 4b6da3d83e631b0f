#!/usr/bin/env python3
"""The GPU job behind the paper's prediction tables: resumable and time-boxed.

Stages, in priority order (each one resumes where the last invocation stopped):

1. ``bench``: ``wam bench train`` (dignet-l, bf16, channels-last, data on the GPU) and ``wam bench infer``.
2. ``store-roi10``: ``wam generate minslope --roi 10`` (the architecture and input tables' store;
   aim for >= 70k training samples, like the paper's 72,241).
3. Architecture table: dignet-l, unet, resunet, dignet-s, terrain-jepa on ROI-10, inputs H+N+A.
4. Input ablation: dignet-l with H, H+N, H+A (H+N+A is the architecture table's dignet-l run).
5. Spatial support: ``store-roi5`` + dignet-l, ``store-global60`` (a smaller store: 300x300 cells a
   sample) + dignet-l; ROI-10 is again the dignet-l run.
6. ``wam evaluate`` of every finished run on val and test, then ``wam table`` for arch, inputs,
   spatial and cross-domain into ``<work>/tables``.

Every command gets the time left (``--time-budget-s``), so one invocation ends within the budget;
re-run the same command line until it prints ``ALL DONE`` (exit status 0; 3 means more to do).
With ``--gpus N`` up to N trainings run at once, one per GPU.

Example (one H100, a 10-minute command limit)::

    python scripts/gpu_train_suite.py --work runs/suite --time-budget-s 540
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ARCH_MODELS = ("dignet-l", "unet", "resunet", "dignet-s", "terrain-jepa")
ABLATION_INPUTS = ("H", "H+N", "H+A")


@dataclass
class Job:
    name: str
    kind: str  # "generate", "train", "evaluate", "bench", "table"
    argv: list[str]
    done: Callable[[], bool] = field(repr=False)
    needs: list[str] = field(default_factory=list)
    gpu: bool = False


def wam(*args: str) -> list[str]:
    return [sys.executable, "-m", "wam.cli.main", *args]


def run_status(run: Path) -> str | None:
    try:
        return json.loads((run / "config.json").read_text()).get("status")
    except (OSError, ValueError):
        return None


def store_done(path: Path, marker: Path) -> bool:
    return marker.exists() and (path / "zarr.json").exists()


def table_fresh(md: Path, runs: list[str], split: str) -> bool:
    """The table exists and is newer than every metrics file it is made of."""
    try:
        return md.exists() and md.stat().st_mtime >= max((Path(r) / f"metrics_{split}.json").stat().st_mtime
                                                           for r in runs)
    except OSError:
        return False


def build_jobs(a: argparse.Namespace) -> list[Job]:
    work = Path(a.work)
    stores = {"roi10": (work / "store_roi10", 10, a.episodes),
              "roi5": (work / "store_roi5", 5, a.roi5_episodes or a.episodes),
              "global60": (work / "store_global60", 60, a.global_episodes)}
    jobs: list[Job] = []
    bench = work / "bench.txt"
    jobs.append(Job("bench", "bench", [], lambda: bench.exists(), gpu=True))
    for key, (path, roi, episodes) in stores.items():
        marker = path.with_suffix(".done")
        jobs.append(Job(f"store-{key}", "generate",
                        wam("generate", "minslope", "--out", str(path), "--episodes", str(episodes),
                            "--workers", str(a.workers), "--seed", str(a.seed), "--roi", str(roi)),
                        (lambda p=path, m=marker: store_done(p, m))))
    runs: dict[str, tuple[Path, str]] = {}

    def add_train(name: str, store_key: str, model: str, inputs: str) -> None:
        run = work / "runs" / name
        runs[name] = (run, store_key)
        store = stores[store_key][0]
        argv = wam("train", "--data", str(store), "--model", model, "--out", str(run), "--inputs", inputs,
                   "--epochs", str(a.epochs), "--seed", str(a.seed), "--batch-size", str(a.batch_size))
        if a.compile:
            argv.append("--compile")
        jobs.append(Job(f"train-{name}", "train", argv,
                        (lambda r=run: run_status(r) in ("done", "early-stopped")),
                        needs=[f"store-{store_key}"], gpu=True))

    for model in ARCH_MODELS:
        add_train(f"arch-{model}", "roi10", model, "H+N+A")
    for inputs in ABLATION_INPUTS:
        add_train(f"inputs-{inputs.replace('+', '')}", "roi10", "dignet-l", inputs)
    add_train("spatial-roi5", "roi5", "dignet-l", "H+N+A")
    add_train("spatial-global60", "global60", "dignet-l", "H+N+A")
    for name, (run, store_key) in runs.items():
        for split in ("val", "test"):
            out = run / f"metrics_{split}.json"
            jobs.append(Job(f"eval-{name}-{split}", "evaluate",
                            wam("evaluate", str(run), "--split", split, "--data", str(stores[store_key][0])),
                            (lambda o=out: o.exists()), needs=[f"train-{name}"], gpu=True))
    tables = work / "tables"
    arch_runs = [str(runs[f"arch-{m}"][0]) for m in ARCH_MODELS]
    input_runs = [str(runs[f"inputs-{i.replace('+', '')}"][0]) for i in ABLATION_INPUTS] + [arch_runs[0]]
    spatial_runs = [str(runs["spatial-roi5"][0]), arch_runs[0], str(runs["spatial-global60"][0])]
    for kind, members, split in (("arch", arch_runs, "val"), ("inputs", input_runs, "val"),
                                 ("spatial", spatial_runs, "val"), ("cross-domain", [arch_runs[0]], "test")):
        md = tables / f"{kind.replace('-', '_')}.md"
        needs = [f"eval-{Path(r).name}-{split}" for r in members]
        jobs.append(Job(f"table-{kind}", "table",
                        wam("table", *members, "--kind", kind, "--out", str(tables), "--split", split),
                        (lambda m=md, rs=members, s=split: table_fresh(m, rs, s)),
                        needs=needs))
    return jobs


def launch(job: Job, remaining: float, gpu_id: int | None, a: argparse.Namespace, log) -> subprocess.Popen:
    argv = list(job.argv)
    if job.kind == "train":
        argv += ["--time-budget-s", f"{max(remaining - a.reserve_s, 1):.0f}"]
    env = dict(os.environ)
    if gpu_id is not None:
        env["CUDA_VISIBLE_DEVICES"] = str(gpu_id)
    if job.kind == "bench":
        steps = [wam("bench", "train", "--model", "dignet-l", "--batch-size", str(a.batch_size)),
                 wam("bench", "train", "--model", "dignet-l", "--batch-size", "256"),
                 wam("bench", "infer", "--model", "dignet-l")]
        script = " && ".join(shlex.join(s) for s in steps)
        argv = ["bash", "-c", f"({script}) > {Path(a.work) / 'bench.tmp'} 2>&1 && "
                              f"mv {Path(a.work) / 'bench.tmp'} {Path(a.work) / 'bench.txt'}"]
    log.write(f"[{time.strftime('%H:%M:%S')}] start {job.name} (gpu {gpu_id}): {' '.join(argv)}\n")
    log.flush()
    out = open(Path(a.work) / "logs" / f"{job.name}.log", "a")
    return subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--work", default="runs/gpu_suite", help="folder for stores, runs, logs and tables")
    p.add_argument("--time-budget-s", type=float, default=540.0, help="wall-clock budget of this invocation")
    p.add_argument("--episodes", type=int, default=300, help="MinSlope episodes of the ROI-5/ROI-10 stores")
    p.add_argument("--roi5-episodes", type=int, default=None,
                   help="episodes of the ROI-5 store (default --episodes)")
    p.add_argument("--global-episodes", type=int, default=16, help="episodes of the Global-60 store")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 2) - 1))
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--gpus", type=int, default=1, help="GPUs to spread trainings over")
    p.add_argument("--per-gpu", type=int, default=1,
                   help="trainings sharing one GPU at once (keep 1: with CUDA-graph steps each training "
                        "keeps the GPU busy; 8 at once on an H100 finished no 71k-sample epoch in 259 s, "
                        "dignet-l alone needs 44 s)")
    p.add_argument("--reserve-s", type=float, default=25.0,
                   help="seconds of the budget kept from trainings for the evaluations and tables after them")
    p.add_argument("--compile", action="store_true", help="torch.compile every model")
    p.add_argument("--only", default="",
                   help="comma-separated job-name prefixes to run, in this order of launch (default all)")
    a = p.parse_args()
    t0 = time.perf_counter()
    work = Path(a.work)
    (work / "logs").mkdir(parents=True, exist_ok=True)
    jobs = build_jobs(a)
    only = [s for s in a.only.split(",") if s]
    if only:
        # The listed order is the launch order: the first prefix a job matches ranks it.
        rank = {j.name: next((i for i, o in enumerate(only) if j.name.startswith(o)), None) for j in jobs}
        jobs = sorted((j for j in jobs if rank[j.name] is not None), key=lambda j: rank[j.name])
    by_name = {j.name: j for j in jobs}
    log = sys.stdout
    running: dict[str, tuple[subprocess.Popen, int | None, float]] = {}
    free_gpus = [g for g in range(a.gpus) for _ in range(a.per_gpu)]
    cpu_busy = False
    failed: set[str] = set()
    tried: set[str] = set()  # ended unfinished in this invocation (time budget): not relaunched

    def ready(j: Job) -> bool:
        return all((n not in by_name) or by_name[n].done() for n in j.needs)

    while True:
        remaining = a.time_budget_s - (time.perf_counter() - t0)
        for name, (proc, gpu, _start) in list(running.items()):
            rc = proc.poll()
            if rc is None:
                continue
            del running[name]
            if gpu is not None:
                free_gpus.append(gpu)
            else:
                cpu_busy = False
            job = by_name[name]
            if job.kind == "generate" and rc == 0:
                Path(job.argv[job.argv.index("--out") + 1]).with_suffix(".done").write_text("ok\n")
            if rc != 0 and not job.done():
                failed.add(name)
            tried.add(name)
            log.write(f"[{time.strftime('%H:%M:%S')}] end {name}: rc {rc}\n")
        pending = [j for j in jobs if not j.done() and j.name not in running and j.name not in failed]
        # A finished run is evaluated before the next training starts (seconds, and a run that ends
        # the budget unevaluated is no use to the tables).
        launchable = sorted((j for j in pending if j.name not in tried), key=lambda j: j.kind != "evaluate")
        if not launchable and not running:
            break
        if remaining < 40:
            break
        for job in launchable:
            if not ready(job) or remaining < 40:
                continue
            if job.kind == "generate":
                # Simulation is CPU work: one store at a time, using every worker.
                if cpu_busy:
                    continue
                cpu_busy = True
                running[job.name] = (launch(job, remaining, None, a, log), None, time.perf_counter())
            elif job.gpu:
                if not free_gpus:
                    continue
                gpu = free_gpus.pop(0)
                running[job.name] = (launch(job, remaining, gpu if a.gpus > 1 else None, a, log), gpu,
                                     time.perf_counter())
            else:
                with open(work / "logs" / f"{job.name}.log", "a") as out:
                    rc = subprocess.run(job.argv, stdout=out, stderr=subprocess.STDOUT,
                                        timeout=max(remaining - 10, 5)).returncode
                tried.add(job.name)
                if rc != 0:
                    failed.add(job.name)
        # Hard stop: leave 15 s to wind down; trainings stop themselves through their budget.
        if remaining < 20:
            break
        time.sleep(2)
    deadline = time.perf_counter() + 15
    for name, (proc, _gpu, _start) in running.items():
        if by_name[name].kind == "generate":
            proc.terminate()  # the store resumes; a half-written episode is never visible
        try:
            proc.wait(timeout=max(deadline - time.perf_counter(), 1))
        except subprocess.TimeoutExpired:
            proc.kill()
    status = {j.name: ("done" if j.done() else "FAILED" if j.name in failed else "pending") for j in jobs}
    for name, st in status.items():
        log.write(f"  {st:8s} {name}\n")
    (work / "status.json").write_text(json.dumps(status, indent=2))
    if all(s == "done" for s in status.values()):
        log.write(f"ALL DONE: tables in {work / 'tables'}\n")
        return 0
    if failed:
        log.write(f"failed: {', '.join(sorted(failed))} (see {work / 'logs'}); re-run to retry\n")
    log.write("more to do: re-run the same command\n")
    return 3


if __name__ == "__main__":
    sys.exit(main())
