"""Stores on S3 from the command line: generate to, validate and train from an S3-compatible server.

The server is moto's (``moto_server``; ``pip install 'wam[remote]' 'moto[server]'``) on a free
loopback port; the S3 client is s3fs, pointed at it by ``AWS_ENDPOINT_URL``.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import time

import numpy as np
import pytest

pytest.importorskip("moto")
s3fs = pytest.importorskip("s3fs")

BUCKET = "wam-test"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    """An S3 server on loopback with one empty bucket; yields an s3fs filesystem on it."""
    exe = shutil.which("moto_server")
    if exe is None:
        pytest.skip("moto_server is not on PATH")
    port = _free_port()
    server = subprocess.Popen([exe, "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    env = {"AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "test", "AWS_DEFAULT_REGION": "us-east-1",
           "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}",
           "WAM_STAGE_DIR": str(tmp_path_factory.mktemp("stage"))}
    with pytest.MonkeyPatch.context() as mp:
        for k, v in env.items():
            mp.setenv(k, v)
        try:
            for _ in range(300):
                try:
                    socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                    break
                except OSError:
                    time.sleep(0.1)
            s3fs.S3FileSystem.clear_instance_cache()
            fs = s3fs.S3FileSystem()
            fs.mkdir(BUCKET)
            yield fs
        finally:
            server.terminate()
            server.wait(timeout=10)
            s3fs.S3FileSystem.clear_instance_cache()


def test_generate_validate_and_train_through_s3(s3, tmp_path, capsys):
    from wam.cli.main import main
    from wam.schemas.store import SampleStore
    from wam.schemas.store.remote import stage_path

    url = f"s3://{BUCKET}/minslope.zarr"
    assert main(["generate", "minslope", "--out", url, "--episodes", "6", "--max-scoops", "5", "--seed", "1",
                 "-q"]) == 0
    assert s3.exists(f"{BUCKET}/minslope.zarr/zarr.json")
    remote, staged = SampleStore.open(url), SampleStore.open(stage_path(url))
    assert len(remote) == len(staged) == 30
    np.testing.assert_array_equal(remote.read("delta_h"), staged.read("delta_h"))

    assert main(["validate", url]) == 0
    assert "valid (30 samples, 6 episodes" in capsys.readouterr().out
    run = tmp_path / "run"
    assert main(["train", "--data", url, "--out", str(run), "--model", "unet", "--epochs", "1",
                 "--batch-size", "8", "--device", "cpu", "-q"]) == 0
    assert (run / "model.safetensors").exists() and (run / "history.csv").exists()

    # A chunk lost on the server: the validator names it, and training refuses the store.
    chunk = next(k for k in s3.find(f"{BUCKET}/minslope.zarr/delta_h") if "/c/" in k)
    s3.rm(chunk)
    assert main(["validate", url]) == 1
    assert "chunk" in capsys.readouterr().out
    assert main(["train", "--data", url, "--out", str(tmp_path / "run2"), "--model", "unet", "--epochs", "1",
                 "--device", "cpu", "-q"]) == 1
    err = capsys.readouterr().err
    assert f"error: {url}: " in err and "chunk" in err, err
    assert not (tmp_path / "run2").exists()
