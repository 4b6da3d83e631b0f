"""Every failure a user can cause ends in one line on stderr, with the path and the cause, no traceback."""

from __future__ import annotations

import os
import pickle
import resource
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from wam.cli.main import main

SRC = str(Path(__file__).resolve().parents[2] / "src")


def one_line_error(err: str, *fragments: str) -> str:
    """The single line of ``err``; fails unless it is one line, an error, and names every fragment."""
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "error:" in lines[0], err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def wam(*argv: str, limit_file_bytes: int | None = None, **kw) -> subprocess.CompletedProcess:
    """``wam ARGV`` in a fresh interpreter (for process limits and pipes)."""

    def limits():
        if limit_file_bytes is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit_file_bytes, limit_file_bytes))

    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "wam.cli.main", *argv], env=env, preexec_fn=limits,
                          capture_output=True, text=True, timeout=300, **kw)


def train_argv(store, run, *, epochs: int) -> list[str]:
    return ["train", "--data", str(store), "--model", "unet", "--out", str(run), "--epochs", str(epochs),
            "--batch-size", "8", "--device", "cpu", "-q"]


@pytest.fixture(scope="module")
def trained_run(module_store, tmp_path_factory):
    """A real one-epoch run folder (weights, optimizer.pt, config) trained through the CLI."""
    run = tmp_path_factory.mktemp("run") / "unet"
    assert main(train_argv(module_store.path, run, epochs=1)) == 0
    return run


# --- bad options -------------------------------------------------------------------------------------------

# (argv with {out} for a path that must stay unwritten, exit status, words the line must hold)
BAD_OPTIONS = [
    (["train", "--data", "{store}", "--out", "{out}", "--batch-size", "0"], 1, "--batch-size must be >= 1"),
    (["train", "--data", "{store}", "--out", "{out}", "--lr", "-1"], 1, "--lr must be >= 0"),
    (["train", "--data", "{store}", "--out", "{out}", "--epochs", "0"], 1, "--epochs must be >= 1"),
    (["train", "--data", "{store}", "--out", "{out}", "--patience", "0"], 1, "--patience must be >= 1"),
    (["train", "--data", "{store}", "--out", "{out}", "--plateau-factor", "1.5"], 1, "--plateau-factor"),
    (["train", "--data", "{store}", "--out", "{out}", "--time-budget-s", "-5"], 1, "--time-budget-s"),
    (["train", "--data", "{store}", "--out", "{out}", "--device", "tpu"], 2, "--device"),
    (["train", "--data", "{store}", "--out", "{out}", "--model", "dignet-xl"], 1, "dignet-xl"),
    (["train", "--data", "{store}", "--out", "{out}", "--inputs", "H+X"], 2, "--inputs"),
    (["plan", "evaluate", "--out", "{out}", "--episodes", "-1"], 2, "--episodes"),
    (["plan", "evaluate", "--out", "{out}", "--max-scoops", "0"], 2, "--max-scoops"),
    (["plan", "train-sac", "--out", "{out}", "--time-budget-s", "-1"], 2, "--time-budget-s"),
    (["plan", "train-proposal", "--data", "simulate", "--out", "{out}", "--batch-size", "0"], 2,
     "--batch-size"),
    (["generate", "minslope", "--out", "{out}", "--episodes", "1", "--roi", "7"], 2, "--roi"),
    (["generate", "minslope", "--out", "{out}", "--episodes", "0"], 2, "--episodes"),
    (["generate", "minslope", "--out", "{out}", "--episodes", "1", "--policy-mix", "2"], 2, "--policy-mix"),
    (["generate", "mpm", "--out", "{out}", "--roi", "60"], 2, "--roi"),
    (["generate", "mpm", "--out", "{out}", "--spacing", "-0.1"], 2, "--spacing"),
    (["generate", "field-logs", "--out", "{out}", "--events", "0"], 2, "--events"),
    (["generate", "chrono-style", "--out", "{out}", "--radius", "0"], 2, "--radius"),
    (["generate", "chrono-style", "--out", "{out}", "--spread", "-0.1"], 2, "--spread"),
    (["generate", "chrono-style", "--out", "{out}", "--format", "deme-csv", "--spread", "1"], 1, "spread"),
    (["generate", "chrono-style", "--out", "{out}", "--section", "-4"], 2, "--section"),
    (["evaluate", "{out}", "--batch-size", "0"], 2, "--batch-size"),
    (["bench", "train", "--roi", "50"], 2, "--roi"),
    (["models", "--device", "gpu0"], 2, "--device"),
    (["inspect", "{store}", "--samples", "0"], 2, "--samples"),
    (["train", "--out", "{out}"], 2, "--data"),
    (["no-such-command"], 2, "no-such-command"),
]


@pytest.mark.parametrize(("argv", "status", "words"), BAD_OPTIONS,
                         ids=[" ".join(a[:3]) for a, _, _ in BAD_OPTIONS])
def test_a_bad_option_is_one_line_and_writes_nothing(argv, status, words, tiny_store, tmp_path, capsys):
    out = tmp_path / "out"
    argv = [a.format(store=tiny_store.path, out=out) for a in argv]
    assert main(argv) == status
    one_line_error(capsys.readouterr().err, words)
    assert not out.exists()


# --- the file system ----------------------------------------------------------------------------------------

def test_a_missing_output_directory_names_the_file(tiny_store, tmp_path, capsys):
    png = tmp_path / "no" / "dir" / "x.png"
    assert main(["inspect", str(tiny_store.path), "--png", str(png)]) == 1
    one_line_error(capsys.readouterr().err, str(png), "No such file or directory")


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys):
    out = tmp_path / "a-file"
    out.write_text("not a store")
    assert main(["generate", "minslope", "--out", str(out), "--episodes", "1", "--max-scoops", "2"]) == 1
    one_line_error(capsys.readouterr().err, str(out))
    assert out.read_text() == "not a store"


def test_a_read_only_directory_names_the_file(tiny_store, tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("this user writes into read-only directories (root)")
        png = locked / "x.png"
        assert main(["inspect", str(tiny_store.path), "--png", str(png)]) == 1
        one_line_error(capsys.readouterr().err, str(png), "Permission denied")
    finally:
        locked.chmod(0o755)


def test_a_read_only_file_system_names_the_file(tiny_store, capsys):
    # /proc refuses new files for every user, root included.
    png = Path("/proc/wam-test.png")
    assert main(["inspect", str(tiny_store.path), "--png", str(png)]) == 1
    one_line_error(capsys.readouterr().err, str(png))


@pytest.fixture
def tiny_disk(tmp_path):
    """A 256 KiB file system (a tmpfs mount: needs root, else the test is skipped)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small file system here")
    yield disk
    subprocess.run(["umount", str(disk)], check=True)


def test_a_full_disk_is_one_line_and_leaves_a_valid_store(tiny_disk, capsys):
    from wam.schemas.validate import validate_store

    out = tiny_disk / "s.zarr"
    assert main(["generate", "minslope", "--out", str(out), "--episodes", "2", "--max-scoops", "5",
                 "--roi", "5", "-q"]) == 1
    one_line_error(capsys.readouterr().err, "No space left on device", str(out))
    assert validate_store(out) == []


def test_the_file_size_limit_is_one_line(tiny_store, tmp_path):
    png = tmp_path / "big.png"
    done = wam("inspect", str(tiny_store.path), "--png", str(png), limit_file_bytes=4096)
    assert done.returncode == 1
    one_line_error(done.stderr, "File too large", str(png))


def test_a_closed_pipe_ends_quietly(tiny_store):
    reader = subprocess.Popen(["head", "-c", "1"], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL)
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    done = subprocess.run([sys.executable, "-m", "wam.cli.main", "inspect", "--json", str(tiny_store.path)],
                          env=env, stdout=reader.stdin, stderr=subprocess.PIPE, text=True, timeout=300)
    reader.stdin.close()
    reader.wait()
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr
    assert done.returncode in (0, 141)


# --- damaged files of a run --------------------------------------------------------------------------

def copy_run(run: Path, dst: Path) -> Path:
    import shutil

    return Path(shutil.copytree(run, dst))


def test_a_truncated_model_safetensors_names_the_file(trained_run, tmp_path, capsys):
    run = copy_run(trained_run, tmp_path / "run")
    weights = run / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    assert main(["evaluate", str(run), "--device", "cpu", "--no-latency"]) == 1
    one_line_error(capsys.readouterr().err, str(weights))


@pytest.mark.parametrize("content", [b"garbage" * 50, b""], ids=["garbage", "empty"])
def test_a_damaged_optimizer_state_names_the_file(trained_run, module_store, tmp_path, capsys, content):
    run = copy_run(trained_run, tmp_path / "run")
    (run / "optimizer.pt").write_bytes(content)
    assert main(train_argv(module_store.path, run, epochs=2)) == 1
    one_line_error(capsys.readouterr().err, str(run / "optimizer.pt"))


class _Payload:
    """Unpickling this runs code: it writes a marker file."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "pickled code ran"))


def test_a_pickled_program_in_optimizer_pt_is_not_run(trained_run, module_store, tmp_path, capsys):
    run = copy_run(trained_run, tmp_path / "run")
    marker = tmp_path / "marker"
    state = torch.load(run / "optimizer.pt", weights_only=True)
    state["payload"] = _Payload(marker)
    with open(run / "optimizer.pt", "wb") as f:
        pickle.dump(state, f, protocol=2)  # torch.load reads plain pickles too
    assert main(train_argv(module_store.path, run, epochs=2)) == 1
    one_line_error(capsys.readouterr().err, str(run / "optimizer.pt"))
    assert not marker.exists()
