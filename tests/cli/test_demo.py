"""``wam demo``: every step is a real subcommand with options its parser accepts; the tiny demo runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from wam.cli.demo import DEMO_SIZES, demo_steps
from wam.cli.main import build_parser, main


@pytest.mark.parametrize("size", sorted(DEMO_SIZES))
def test_every_demo_step_parses_as_a_wam_command(tmp_path: Path, size: str):
    parser = build_parser()
    steps = demo_steps(tmp_path, size=DEMO_SIZES[size], workers=2, device="cpu", seed=0)
    assert [title for title, _ in steps]  # not empty
    for title, argv in steps:
        args = parser.parse_args([str(a) for a in argv])
        assert callable(getattr(args, "_run", None)), f"step {title!r} does not reach a command"


@pytest.mark.slow
def test_tiny_demo_runs_end_to_end(tmp_path: Path):
    assert main(["demo", "--out", str(tmp_path), "--size", "tiny", "--device", "cpu"]) == 0
    for produced in ("minslope.zarr/zarr.json", "samples.png", "plan/table5.md", "plan/progress.md",
                     "tables/arch.md", "tables/cross_domain.md"):
        assert (tmp_path / produced).exists(), produced
