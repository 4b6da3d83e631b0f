"""wam.adapters: per-domain conversion of scoops into the sample schema.

:mod:`wam.adapters.core` is the one place a scoop becomes a sample; domain adapters live beside it.
"""

from __future__ import annotations

from wam.adapters.core import make_inputs, make_inputs_batch, make_sample, stack_samples

__all__ = ["make_inputs", "make_inputs_batch", "make_sample", "stack_samples"]
