"""GPU domains on Dask: batches of piles as tasks, pinned to GPU workers, the same store as one process."""

from __future__ import annotations

from pathlib import Path

import pytest

from wam.datagen.executors import device_resources, open_executor
from wam.errors import InputError

pytest.importorskip("distributed")


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _differing_samples(a: Path, b: Path) -> dict[str, list[int]]:
    """Per data array of two stores, the samples where they differ (a failure that says where)."""
    import numpy as np

    from wam.schemas.store import SampleStore
    from wam.schemas.store.integrity import arrays_of_version

    sa, sb = SampleStore.open(a), SampleStore.open(b)
    out = {}
    for name in arrays_of_version(sa.schema_version):
        x, y = sa.read(name), sb.read(name)
        if x.shape != y.shape:
            out[name] = [-1]
            continue
        same = [np.array_equal(x[i], y[i], equal_nan=x.dtype.kind == "f") for i in range(len(x))]
        if not all(same):
            out[name] = [i for i, ok in enumerate(same) if not ok]
    return out


def _worker_name(_task) -> str:
    from distributed import get_worker

    return get_worker().name


@pytest.fixture
def cpu_and_gpu_workers():
    """An in-process cluster of two workers, of which only ``gpu`` declares a GPU."""
    from distributed import Scheduler, SpecCluster, Worker

    gpu = {"nthreads": 1, "resources": {"GPU": 1}}
    cluster = SpecCluster(scheduler={"cls": Scheduler, "options": {"dashboard_address": ":0"}},
                          workers={"cpu": {"cls": Worker, "options": {"nthreads": 1}},
                                   "gpu": {"cls": Worker, "options": gpu}})
    yield cluster
    cluster.close()


def test_gpu_tasks_run_only_on_workers_that_declare_a_gpu(cpu_and_gpu_workers):
    assert device_resources("cuda:1") == {"GPU": 1} and device_resources("cpu") is None
    with open_executor(scheduler=cpu_and_gpu_workers.scheduler_address, resources={"GPU": 1},
                       log=None) as executor:
        assert set(executor.map(_worker_name, range(6))) == {"gpu"}
    with open_executor(scheduler=cpu_and_gpu_workers.scheduler_address, log=None) as executor:
        assert len(list(executor.map(_worker_name, range(6)))) == 6  # CPU tasks go to either


def test_a_cluster_without_gpu_workers_is_refused():
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, processes=False, dashboard_address=":0") as cluster:
        with pytest.raises(InputError, match="--resources GPU=1"), \
                open_executor(scheduler=cluster.scheduler_address, resources={"GPU": 1}, log=None):
            pass


def test_dem_batches_on_a_local_cluster_write_the_local_store_byte_for_byte(tmp_path):
    pytest.importorskip("warp")
    from wam.datagen.dem.generate import generate_dem
    from wam.schemas.store import SampleStore
    from wam.schemas.validate import validate_store

    # Two batches of one small pile each (0.25 m spheres on a 6 m section, 1 s settles): the two
    # worker processes simulate them side by side and finish in either order.
    kw = dict(episodes=2, scoops=1, device="cpu", radius_m=0.25, envs=1, seed=3, section_m=6.0,
              settle_s=1.0, log=lambda _m: None, progress=False)
    here = generate_dem(tmp_path / "here.zarr", **kw)
    dask = generate_dem(tmp_path / "dask.zarr", scheduler="local:2", **kw)
    assert here["samples"] == dask["samples"] == 2
    assert here["particles_per_pile"] == dask["particles_per_pile"]
    assert validate_store(tmp_path / "dask.zarr") == []
    assert SampleStore.open(tmp_path / "dask.zarr").read("episode").tolist() == [0, 1]
    assert _differing_samples(tmp_path / "here.zarr", tmp_path / "dask.zarr") == {}
    assert _files(tmp_path / "here.zarr") == _files(tmp_path / "dask.zarr")


@pytest.mark.slow
def test_mpm_batches_on_a_local_cluster_write_the_local_store_byte_for_byte(tmp_path):
    pytest.importorskip("newton")
    from wam.datagen.mpm.generate import generate_mpm
    from wam.datagen.mpm.settings import COARSE

    # Two batches of one coarse pile (0.4 m particles on an 8 m section), one scoop each.
    kw = dict(episodes=2, scoops=1, device="cpu", settings=COARSE.with_(spacing_m=0.4), envs=1, seed=5,
              section_m=8.0, log=lambda _m: None, progress=False)
    here = generate_mpm(tmp_path / "here.zarr", **kw)
    dask = generate_mpm(tmp_path / "dask.zarr", scheduler="local:2", **kw)
    assert here["samples"] == dask["samples"] == 2
    assert not (tmp_path / "dask.zarr.ckpt").exists()
    assert _files(tmp_path / "here.zarr") == _files(tmp_path / "dask.zarr")


@pytest.mark.gpu
def test_dem_batches_run_on_a_gpu_worker(tmp_path):
    pytest.importorskip("warp")
    from wam.datagen.dem.generate import generate_dem
    from wam.datagen.warp_env import init_warp
    from wam.schemas.store import SampleStore
    from wam.schemas.validate import validate_store

    init_warp()
    import warp as wp

    if wp.get_cuda_device_count() == 0:
        pytest.skip("needs CUDA")
    # local:1 on CUDA: one worker declaring GPU=1 takes the two batches one after the other.
    out = tmp_path / "gpu.zarr"
    summary = generate_dem(out, episodes=2, scoops=2, device="cuda", radius_m=0.2, envs=1, seed=3,
                           section_m=8.0, settle_s=1.0, scheduler="local:1", log=lambda _m: None,
                           progress=False)
    assert summary["samples"] == 4 and validate_store(out) == []
    store = SampleStore.open(out)
    assert store.read("episode").tolist() == [0, 0, 1, 1]
    assert store.provenance["simulator"]["device"].startswith("cuda")
