"""The executors behind generation: tasks' progress ticks reach the caller, per scoop in MinSlope."""

from __future__ import annotations

import re

import pytest

from wam.datagen.executors import open_executor, tick
from wam.datagen.minslope.generate import GenerateConfig, generate


def _three_ticks(task: int) -> int:
    tick(3)
    return task


@pytest.mark.parametrize("workers", [1, 2])
def test_ticks_of_every_task_are_counted(workers):
    with open_executor(workers=workers) as executor:
        assert sorted(executor.map(_three_ticks, range(5))) == [0, 1, 2, 3, 4]
        assert executor.ticks == 15


def test_minslope_progress_advances_within_an_episode(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("WAM_PROGRESS_INTERVAL_S", "0.05")
    summary = generate(tmp_path / "one", GenerateConfig(episodes=1, seed=3, roi="roi5", max_scoops=40),
                       progress=True)
    counts = [int(n) for n in re.findall(r"minslope\D*?(\d+)/", capsys.readouterr().err)]
    # One episode: a per-episode count would jump from 0 to the end; per scoop it passes between.
    assert any(0 < n < summary["scoops"] for n in counts), counts
