"""``wam train --config FILE.yaml``: options from a file, the command line overriding them."""

from __future__ import annotations

import pytest

from wam.cli.config_file import resolve_config
from wam.cli.main import build_parser, main
from wam.errors import InputError


def parse(*argv):
    return resolve_config(build_parser().parse_args(["train", *map(str, argv)]))


def test_file_values_apply_and_flags_override_them(tmp_path):
    cfg = tmp_path / "train.yaml"
    cfg.write_text("data: ms.zarr\nout: runs/a\nbatch-size: 64\nlr: '3e-4'\nmodel: unet\nno_balance: true\n"
                   "cuda-graphs: false\n")
    args = parse("--config", cfg, "--lr", "1e-2", "--out", "runs/b")
    assert (args.data, args.out, args.batch_size, args.lr) == ("ms.zarr", "runs/b", 64, 1e-2)
    assert args.model == "unet"
    assert args.balanced is False and args.cuda_graphs is False
    assert args.epochs == 100 and args.inputs == "H+N+A"  # parser defaults where neither gives one
    plain = parse("--data", "x.zarr", "--out", "r")
    assert (plain.batch_size, plain.cuda_graphs, plain.balanced) == (32, True, True)


@pytest.mark.parametrize("text, message", [
    ("data: a\nout: b\nbatchsize: 3\n", "unknown option 'batchsize'"),
    ("data: a\nout: b\ninputs: XYZ\n", "--inputs must be one of"),
    ("out: b\n", "--data is required"),
    ("[1, 2]\n", "a config file is a mapping"),
])
def test_bad_config_files_are_one_line_errors(tmp_path, text, message):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    with pytest.raises(InputError, match=message):
        parse("--config", cfg)


def test_train_runs_from_a_config_file(tiny_store, tmp_path, capsys):
    cfg = tmp_path / "train.yaml"
    cfg.write_text(f"data: {tiny_store.path}\nout: {tmp_path / 'run'}\nmodel: unet\nepochs: 1\n"
                   "batch-size: 8\ndevice: cpu\n")
    assert main(["train", "--config", str(cfg)]) == 0
    assert "1 epochs" in capsys.readouterr().out
    assert main(["train", "--config", str(tmp_path / "missing.yaml")]) == 1
    assert "cannot read the config file" in capsys.readouterr().err
