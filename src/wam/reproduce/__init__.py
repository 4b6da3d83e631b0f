"""``wam reproduce``: the published results as targets of plain ``wam`` commands, declared as data.

The targets, their steps and every flag they pass live in ``targets.yaml`` beside this module;
:mod:`wam.reproduce.spec` reads them, :mod:`wam.reproduce.runner` runs them (resumable and
time-boxed) and :mod:`wam.reproduce.markdown` prints them for docs/reproduce.md.
"""

from wam.reproduce.markdown import render_commands
from wam.reproduce.runner import MORE_TO_DO, RunReport, StepFailed, run_target, step_done
from wam.reproduce.spec import TARGETS_FILE, Output, Spec, Step, Target, load_spec

__all__ = ["MORE_TO_DO", "TARGETS_FILE", "Output", "RunReport", "Spec", "Step", "StepFailed", "Target",
           "load_spec", "render_commands", "run_target", "step_done"]
