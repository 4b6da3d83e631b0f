"""``import wam``: a few public names, each the object of its one canonical module, loaded lazily."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import wam


def test_import_wam_is_light():
    code = ("import sys, wam; heavy = sorted(m for m in ('torch', 'numba', 'warp', 'zarr', 'mujoco') "
            "if m in sys.modules); print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_public_names_are_their_canonical_objects():
    assert wam.__all__[0] == "__version__" and len(set(wam.__all__)) == len(wam.__all__)
    for name, module in wam._EXPORTS.items():
        assert getattr(wam, name) is getattr(importlib.import_module(module), name), name
    assert set(wam.__all__) <= set(dir(wam))
    # A subpackage name is never shadowed by an export.
    assert not {n.lower() for n in wam._EXPORTS} & {"geometry", "schemas", "datagen", "adapters", "datasets",
                                                     "train", "plan", "cli", "io", "errors"}


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = wam.nope
