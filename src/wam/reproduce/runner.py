"""Run a reproduce target: each step's ``wam`` command in turn, resumable and time-boxed.

A step is done when a stamp of its exact command (``WORK/.reproduce/STEP.json``, written after the
command succeeded) exists and every output is complete; a done step is skipped unless a step it
reads from ran again in this invocation. With a time budget, a subcommand that has a budget flag
gets the seconds left; any other is stopped (its process group terminated) when the budget ends.
The generators, trainers and evaluators all resume, so a stopped step continues on the next run.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from wam.errors import InputError, WamError
from wam.reproduce.spec import Spec, Step, Target
from wam.schemas.atomic_store import atomic_write_bytes

__all__ = ["MORE_TO_DO", "RunReport", "StepFailed", "dependencies", "run_target", "step_done"]

MORE_TO_DO = 3  # exit status of a target that the time budget ended before its last step
# A step is not started with less time left than this (seconds): it could not do anything useful.
MIN_START_S = 5.0
# Seconds a budget-aware subcommand gets less than what is left, to wind down and write its files.
BUDGET_GRACE_S = 15.0
# Seconds between SIGTERM and SIGKILL when a step is stopped at the end of the budget.
TERM_GRACE_S = 10.0


class StepFailed(WamError):
    """A step's command failed; the message names the step, its exit status and its log."""


@dataclass
class RunReport:
    """What a run did: the steps it skipped, ran and left, and whether the target is complete."""

    target: str
    skipped: list[str] = field(default_factory=list)
    ran: list[str] = field(default_factory=list)
    left: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.left


def _stamp_path(spec: Spec, step: Step) -> Path:
    return spec.work / ".reproduce" / f"{step.name}.json"


def step_done(spec: Spec, step: Step) -> bool:
    """The step's stamp matches its command and every output is complete."""
    try:
        stamp = json.loads(_stamp_path(spec, step).read_text())
    except (OSError, ValueError):
        return False
    return stamp.get("argv") == list(step.argv) and all(o.complete() for o in step.outputs)


def _nested(a: str, b: str) -> bool:
    return a == b or a.startswith(b.rstrip("/") + "/") or b.startswith(a.rstrip("/") + "/")


def dependencies(steps: Iterable[Step]) -> dict[str, set[str]]:
    """For each step, the earlier steps whose outputs it reads (an argument inside or around an output)."""
    steps = list(steps)
    deps: dict[str, set[str]] = {}
    for j, later in enumerate(steps):
        words = [os.path.normpath(w) for w in later.argv[1:] if not w.startswith("-")]
        deps[later.name] = {
            earlier.name for earlier in steps[:j]
            if any(_nested(w, os.path.normpath(o.path)) for o in earlier.outputs for w in words)
        }
    return deps


def _tee(stream, sinks: list) -> None:
    for line in iter(stream.readline, ""):
        for sink in sinks:
            sink.write(line)
            sink.flush()
    stream.close()


def _stop(proc: subprocess.Popen) -> None:
    """End the step's process group (the command and its worker processes), politely first."""
    for sig, wait_s in ((signal.SIGTERM, TERM_GRACE_S), (signal.SIGKILL, None)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue
    proc.wait()


def _execute(argv: list[str], *, log_path: Path, stdout_path: Path | None, echo, timeout_s: float | None
             ) -> int | None:
    """Run ``argv``; its output goes to the log (and ``echo``). ``None`` when stopped at ``timeout_s``."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "a") as log:
        log.write(f"$ {' '.join(argv)}\n")
        log.flush()
        sinks = [log] + ([echo] if echo is not None else [])
        out_file = None
        if stdout_path is not None:
            stdout_path.parent.mkdir(parents=True, exist_ok=True)
            out_file = open(stdout_path.with_name(f".{stdout_path.name}.partial"), "w")
        proc = subprocess.Popen(argv, stdout=out_file or subprocess.PIPE,
                                stderr=subprocess.PIPE if out_file else subprocess.STDOUT,
                                text=True, start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        reader = threading.Thread(target=_tee, args=(proc.stderr if out_file else proc.stdout, sinks),
                                  daemon=True)
        reader.start()
        try:
            rc = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            _stop(proc)
            rc = None
        except BaseException:
            _stop(proc)
            raise
        finally:
            reader.join(timeout=5)
            if out_file is not None:
                out_file.close()
        if out_file is not None:
            partial = Path(out_file.name)
            if rc == 0:
                text = partial.read_text()
                partial.replace(stdout_path)
                for sink in sinks:
                    sink.write(text)
            else:
                partial.unlink(missing_ok=True)
        return rc


def _remove_unfinished(spec: Spec, step: Step) -> None:
    """Remove what an interrupted run of a ``restart`` step left, inside the work folder only."""
    work = spec.work.resolve()
    for out in step.outputs:
        path = out.path.resolve()
        if work not in path.parents:
            raise InputError(f"step {step.name}: output {out.path} lies outside the work folder {spec.work}; "
                             "remove it yourself before running the step")
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def run_target(spec: Spec, target: Target, *, time_budget_s: float | None = None,
               available: Callable[[Step], bool] = lambda step: True,
               say: Callable[[str], None] = print, echo=None,
               python: str = sys.executable) -> RunReport:
    """Run ``target``'s steps that are not done, within ``time_budget_s`` seconds (no limit: ``None``).

    ``available(step)`` says whether this installation has the step's subcommand; ``say`` gets one
    line per step; the commands' own output goes to ``WORK/logs/STEP.log`` and, when given, to the
    text stream ``echo``.
    """
    t0 = time.monotonic()
    report = RunReport(target.name)
    missing = [s for s in target.steps if not available(s)]
    if missing:
        raise InputError(f"target {target.name} needs `{' '.join(missing[0].argv[:3])}`, "
                         "which this installation of wam does not have")
    deps = dependencies(target.steps)
    for i, step in enumerate(target.steps):
        stale = deps[step.name] & set(report.ran)
        if not stale and step_done(spec, step):
            report.skipped.append(step.name)
            say(f"[{step.name}] done, skipped")
            continue
        left_s = None if time_budget_s is None else time_budget_s - (time.monotonic() - t0)
        if left_s is not None and left_s < MIN_START_S:
            report.left = [s.name for s in target.steps[i:]]
            break
        argv = [python, "-m", "wam.cli.main", *step.argv[1:]]
        flag = next((f for words, f in spec.budget_flags.items() if step.invokes(words)), None)
        if flag is not None and left_s is not None:
            argv += [flag, f"{max(left_s - BUDGET_GRACE_S, 1.0):.0f}"]
        if step.restart:
            _remove_unfinished(spec, step)
        _stamp_path(spec, step).unlink(missing_ok=True)
        say(f"[{step.name}] {step.command}" + (f"  ({left_s:.0f} s left)" if left_s is not None else ""))
        log_path = spec.work / "logs" / f"{step.name}.log"
        rc = _execute(argv, log_path=log_path, stdout_path=step.stdout, echo=echo, timeout_s=left_s)
        report.ran.append(step.name)
        finished = rc == 0 and all(o.complete() for o in step.outputs)
        budget_ended = rc == 0 and not finished and flag is not None and left_s is not None
        if rc is None or rc == MORE_TO_DO or budget_ended:
            say(f"[{step.name}] stopped by the time budget; run the same command again to continue")
            report.left = [s.name for s in target.steps[i:]]
            break
        if rc != 0:
            raise StepFailed(f"step {step.name} failed (exit status {rc}); its log is {log_path}")
        if not finished:
            incomplete = ", ".join(str(o.path) for o in step.outputs if not o.complete())
            raise StepFailed(f"step {step.name} ended without completing {incomplete}; its log is {log_path}")
        atomic_write_bytes(_stamp_path(spec, step), json.dumps(
            {"argv": list(step.argv), "finished_unix_s": time.time()}, indent=1).encode())
    return report
