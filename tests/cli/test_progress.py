"""The one progress helper: lines with rate and ETA off a terminal, nothing when disabled or off rank 0."""

from __future__ import annotations

import io

from wam.progress import Progress, format_seconds, progress_bar


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_off_a_terminal_it_prints_lines_with_rate_and_eta():
    log = io.StringIO()
    bar = progress_bar(total=40, desc="minslope", unit="scoop", stream=log, interval_s=0.0)
    assert isinstance(bar, Progress)
    for _ in range(10):
        bar.update(1)
    bar.set_postfix(loss="0.1234")
    bar.update(10)
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 12  # one per update (interval 0) and the last
    assert lines[0].startswith("minslope: 1/40 scoop (2%)") and "ETA" in lines[0]
    assert "20/40 scoop (50%)" in lines[10] and "loss=0.1234" in lines[10]
    assert " scoop/s" in lines[10] or " s/scoop" in lines[10]
    assert lines[-1].startswith("minslope: done, 20/40 scoop in ")


def test_lines_come_at_most_once_per_interval():
    log = io.StringIO()
    bar = progress_bar(range(1000), desc="validate", unit="block", stream=log, interval_s=3600.0)
    assert sum(1 for _ in bar) == 1000 and bar.n == 1000
    assert log.getvalue() == ""  # nothing printed: a short job leaves no trace in a log


def test_disabled_and_other_ranks_print_nothing(monkeypatch):
    log = io.StringIO()
    bar = progress_bar(total=3, stream=log, interval_s=0.0, disable=True)
    bar.update(3)
    bar.close()
    monkeypatch.setenv("RANK", "1")
    other = progress_bar(total=3, stream=log, interval_s=0.0)
    other.update(3)
    other.close()
    assert log.getvalue() == ""
    monkeypatch.setenv("RANK", "0")
    shown = progress_bar(total=3, stream=log, interval_s=0.0)
    shown.update(3)
    assert log.getvalue()


def test_a_terminal_gets_a_tqdm_bar():
    from tqdm import tqdm

    bar = progress_bar(total=5, desc="epoch 1/2", unit="step", stream=Terminal(), leave=False)
    assert isinstance(bar, tqdm)
    bar.close()


def test_format_seconds():
    assert format_seconds(3.4) == "3s" and format_seconds(123) == "2m03s"
    assert format_seconds(3723) == "1h02m03s"
