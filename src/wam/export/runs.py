"""Export of trained runs: an ONNX graph (or a TensorRT engine), checked against torch.

``wam export PATH --format FORMAT --out DIR`` dispatches on what PATH is (:func:`path_kind`) and on the
format, through a registry (:func:`register_exporter`), so stores can get their own formats beside the
runs' ones. This module registers:

- ``world-model`` run + ``onnx``: ``world_model.onnx`` (input ``x`` ``[batch, C, R, R]``, the normalized
  input channels; outputs ``delta_h_n`` ``[batch, R, R]`` = delta_h / s_H and ``volume_n`` ``[batch]``
  = V / s_V), plus the run's ``config.json`` and ``norm.json``, so the folder is a world model on its
  own (:class:`wam.train.onnx_predictor.OnnxWorldModel`);
- ``proposal`` run + ``onnx``: ``proposal_denoiser.onnx``, the DDPM's noise prediction
  ``eps(x [batch, 7], k [batch] int64, height_m [batch, 60, 60], cond [batch, 2])`` (the terrain encoder
  and conditioning included), plus the run's ``proposal.json``;
- either run + ``tensorrt``: the ONNX export and a serialized engine ``*.plan`` built from it (FP32, or
  FP16 with ``fp16``), for batch 1 up to ``max_batch``; needs the ``tensorrt`` wheel and a CUDA GPU.

Every graph is opset :data:`OPSET` with a dynamic batch axis, and is checked before the folder is
written: onnxruntime (CPU) against the torch forward in fp32 on real samples (the run's store, or
``store``, for a world model; the MinSlope validation piles' terrain for a proposal model). The check
fails unless ``|onnx - torch| <= atol + rtol |torch|`` everywhere (normalized output units); the
errors found are kept in ``export.json``. The folder is built beside ``out`` and renamed into place,
so a failed export leaves nothing half-written.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from wam.errors import InputError, WamError
from wam.train.onnx_predictor import EXPORT_MANIFEST

__all__ = [
    "ATOL",
    "DENOISER_ONNX",
    "MANIFEST",
    "OPSET",
    "RTOL",
    "WORLD_MODEL_ONNX",
    "ExportCheckError",
    "TensorRTForward",
    "build_tensorrt_engine",
    "export",
    "export_onnx_graph",
    "exporters",
    "path_kind",
    "register_exporter",
    "tensorrt_missing",
]

OPSET = 17
# Agreement asked of an exported graph with torch's fp32 forward, in normalized output units
# (delta_h / s_H, V / s_V, or the DDPM's eps): float32 rounding of reordered convolutions is ~1e-5.
ATOL = 1e-4
RTOL = 1e-4
MANIFEST = EXPORT_MANIFEST
WORLD_MODEL_ONNX = "world_model.onnx"
DENOISER_ONNX = "proposal_denoiser.onnx"
WORLD_MODEL_ENGINE = "world_model.plan"
DENOISER_ENGINE = "proposal_denoiser.plan"


class ExportCheckError(WamError):
    """An exported graph disagrees with the torch model beyond the tolerance."""


# --------------------------------------------------------------------------------- what PATH is
def path_kind(path: str | os.PathLike) -> str:
    """``"world-model"`` (a ``wam train`` run), ``"proposal"`` (a ``wam plan train-proposal`` run),
    ``"export"`` (a folder written by :func:`export`) or ``"store"`` (a sample store).

    Raises:
        InputError: When PATH is none of these.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file or folder")
    if (p / MANIFEST).is_file():
        return "export"
    if all((p / n).is_file() for n in ("model.safetensors", "config.json", "norm.json")):
        return "world-model"
    if (p / "proposal.json").is_file() and (p / "proposal.safetensors").is_file():
        return "proposal"
    if (p / "zarr.json").is_file():
        return "store"
    raise InputError(f"{p}: not a world-model run, a proposal-model run, an export or a sample store")


_EXPORTERS: dict[tuple[str, str], Callable[..., dict]] = {}


def register_exporter(kind: str, fmt: str, fn: Callable[..., dict]) -> None:
    """Register ``fn(path, out, **options) -> manifest`` for paths of ``kind`` and format ``fmt``."""
    _EXPORTERS[(kind, fmt)] = fn


def exporters() -> dict[str, list[str]]:
    """The registered formats of each path kind."""
    out: dict[str, list[str]] = {}
    for kind, fmt in _EXPORTERS:
        out.setdefault(kind, []).append(fmt)
    return out


def export(path: str | os.PathLike, *, fmt: str, out: str | os.PathLike, **options: Any) -> dict:
    """Export PATH in format ``fmt`` into folder ``out``; returns the manifest written there."""
    kind = path_kind(path)
    fn = _EXPORTERS.get((kind, fmt))
    if fn is None:
        have = exporters().get(kind, [])
        raise InputError(f"{path}: a {kind} has no {fmt!r} export "
                         f"({'formats: ' + ', '.join(have) if have else 'no formats for it'})")
    return fn(Path(path), Path(out), **options)


# --------------------------------------------------------------------------------- folder writing
def _staging(out: Path) -> Path:
    if out.exists() and not (out / MANIFEST).is_file() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"{out}: exists and is not an export folder; choose an empty or new --out")
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    return tmp


def _publish(tmp: Path, out: Path, manifest: dict) -> dict:
    (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True))
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    return manifest


def export_onnx_graph(module: torch.nn.Module, args: tuple, path: Path, *, inputs: list[str],
                      outputs: list[str], opset: int) -> None:
    """Trace ``module`` on ``args`` into an ONNX file with a dynamic batch axis on every input and output."""
    try:
        import onnx  # noqa: F401  (torch.onnx.export needs it)
    except ImportError as err:
        raise InputError("ONNX export needs the onnx package: pip install 'wam[export]'") from err
    dynamic = {name: {0: "batch"} for name in (*inputs, *outputs)}
    with warnings.catch_warnings():
        # The TorchScript exporter warns that it is deprecated and about traced shape checks; it is the
        # one that needs no extra packages, and the check below is what vouches for the graph.
        warnings.simplefilter("ignore")
        torch.onnx.export(module, args, os.fspath(path), input_names=inputs, output_names=outputs,
                          dynamic_axes=dynamic, opset_version=int(opset), dynamo=False)


def _ort_session(path: Path):
    try:
        import onnxruntime as ort
    except ImportError as err:
        raise InputError("checking an ONNX export needs onnxruntime: pip install 'wam[export]'") from err
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = max(1, torch.get_num_threads())
    return ort.InferenceSession(os.fspath(path), opts, providers=["CPUExecutionProvider"])


def _compare(name: str, got: np.ndarray, ref: np.ndarray, *, atol: float, rtol: float,
             mask: np.ndarray | None = None) -> float:
    got, ref = np.asarray(got, np.float64).reshape(ref.shape), np.asarray(ref, np.float64)
    if mask is not None:
        got, ref = got[mask], ref[mask]
    err = np.abs(got - ref)
    worst = float(err.max()) if err.size else 0.0
    bad = err > atol + rtol * np.abs(ref)
    if bad.any() or not np.isfinite(got).all():
        raise ExportCheckError(f"{name}: the exported graph differs from torch by up to {worst:.3g} "
                               f"(tolerance {atol:g} + {rtol:g} |torch|) on {int(bad.sum())} values")
    return worst


def _versions() -> dict[str, str]:
    import onnx
    import onnxruntime

    return {"torch": torch.__version__, "onnx": onnx.__version__, "onnxruntime": onnxruntime.__version__}


# --------------------------------------------------------------------------------- world model
def _real_world_model_inputs(config, norm, store: str | os.PathLike | None, samples: int, where: Path):
    """Normalized inputs ``[n, C, R, R]`` of up to ``samples`` real samples (val split, else any)."""
    from wam.datasets.torch_dataset import channel_indices, normalize_inputs
    from wam.schemas.store import SampleStore

    path = store or config.data
    if not path or not Path(path).exists():
        raise InputError(f"{where}: the check needs real samples, but the run's store "
                         f"{config.data or '(none)'} is not here: pass --store")
    st = SampleStore.open(path)
    if int(st.roi_cells) != int(config.roi_cells or st.roi_cells):
        raise InputError(f"{path}: ROI of {st.roi_cells} cells, the run was trained on {config.roi_cells}")
    idx = np.asarray(st.split_indices("val"))
    if len(idx) == 0:
        idx = np.arange(len(st))
    idx = idx[np.linspace(0, len(idx) - 1, min(int(samples), len(idx))).astype(np.int64)]
    idx = np.unique(idx)
    arrays = {n: st.read(n, idx) for n in ("height", "normals", "sweep", "dig_depth", "valid")}
    x = normalize_inputs(arrays["height"], arrays["normals"], arrays["sweep"], arrays["dig_depth"],
                         arrays["valid"], norm=norm, channels=channel_indices(config.inputs),
                         source=str(path))
    return x, arrays["valid"].astype(bool), os.fspath(path)


def _export_world_model_onnx(run: Path, out: Path, *, store: str | None = None, samples: int = 64,
                             opset: int = OPSET, atol: float = ATOL, rtol: float = RTOL, **_: Any) -> dict:
    from wam.datasets.torch_dataset import channel_indices
    from wam.train.checkpoint import CONFIG, NORM, load_checkpoint

    model, config, norm = load_checkpoint(run, device="cpu")
    x, valid, source = _real_world_model_inputs(config, norm, store, samples, run)
    c, r = len(channel_indices(config.inputs)), int(x.shape[-1])
    tmp = _staging(out)
    try:
        example = torch.from_numpy(x[: min(2, len(x))])
        export_onnx_graph(model, (example,), tmp / WORLD_MODEL_ONNX, inputs=["x"],
                     outputs=["delta_h_n", "volume_n"], opset=opset)
        with torch.inference_mode():
            dh, vol = model(torch.from_numpy(x))
        dh, vol = dh.float().numpy(), vol.float().reshape(-1).numpy()
        got_dh, got_vol = _ort_session(tmp / WORLD_MODEL_ONNX).run(None, {"x": x})
        check = {
            "samples": len(x), "store": source, "atol": atol, "rtol": rtol, "backend": "onnxruntime CPU",
            "max_abs_err_delta_h_n": _compare("delta_h_n", got_dh, dh, atol=atol, rtol=rtol, mask=valid),
            "max_abs_err_volume_n": _compare("volume_n", got_vol, vol, atol=atol, rtol=rtol),
        }
        shutil.copy2(run / CONFIG, tmp / CONFIG)
        shutil.copy2(run / NORM, tmp / NORM)
        manifest = {
            "kind": "world-model", "format": "onnx", "source": os.fspath(run), "opset": int(opset),
            "model": config.model, "inputs_set": config.inputs, "roi_cells": r,
            "files": {"onnx": WORLD_MODEL_ONNX, "config": CONFIG, "norm": NORM},
            "inputs": {"x": ["batch", c, r, r]},
            "outputs": {"delta_h_n": ["batch", r, r], "volume_n": ["batch"]},
            "check": check, "versions": _versions(),
        }
        return _publish(tmp, out, manifest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


# --------------------------------------------------------------------------------- proposal DDPM
def _gradient_by_slices(f: torch.Tensor, *, spacing: float, dim: int, edge_order: int = 1):
    """``torch.gradient`` (edge order 1) written with slices: ONNX has no gradient operator. Central
    differences inside, one-sided ones at the two edges, as torch computes them."""
    if edge_order != 1:
        raise ValueError("only edge_order 1 has a slicing form here")
    n = f.shape[dim]
    inner = (f.narrow(dim, 2, n - 2) - f.narrow(dim, 0, n - 2)) / (2.0 * spacing)
    first = (f.narrow(dim, 1, 1) - f.narrow(dim, 0, 1)) / spacing
    last = (f.narrow(dim, n - 1, 1) - f.narrow(dim, n - 2, 1)) / spacing
    return (torch.cat([first, inner, last], dim=dim),)


@contextlib.contextmanager
def _traceable_gradient():
    """While tracing, ``torch.gradient`` is :func:`_gradient_by_slices` (the check below compares the
    graph with the unpatched torch forward)."""
    real = torch.gradient
    torch.gradient = _gradient_by_slices
    try:
        yield
    finally:
        torch.gradient = real


class _Denoiser(torch.nn.Module):
    """The proposal network's ``eps(x, k, height_m, cond)`` as one traceable module."""

    def __init__(self, net: torch.nn.Module):
        super().__init__()
        self.net = net

    def forward(self, x, k, height_m, cond):
        return self.net(x, k, height_m, cond)


def _real_proposal_inputs(model, samples: int) -> tuple[np.ndarray, ...]:
    """Denoiser inputs on the terrain of the MinSlope validation piles: every diffusion index, actions
    and conditions drawn from a fixed seed."""
    from wam.datagen.minslope import MinSlopeEnv, validation_configurations

    T = model.config.num_train_timesteps
    piles = max(1, -(-int(samples) // T))
    heights = []
    for pile, material, seed in validation_configurations(piles):
        terrain = MinSlopeEnv(pile, material, seed=seed).reset()
        heights.append(model.prepare_height(np.asarray(terrain.z)))
    rng = np.random.default_rng(0)
    n = piles * T
    height = np.repeat(np.stack(heights).astype(np.float32), T, axis=0)
    k = np.tile(np.arange(T, dtype=np.int64), piles)
    x = rng.standard_normal((n, 7)).astype(np.float32)
    cond = np.stack([rng.uniform(0.1, 1.0, n), rng.uniform(0.2, 1.0, n)], axis=1).astype(np.float32)
    return x, k, height, cond


def _export_proposal_onnx(run: Path, out: Path, *, samples: int = 64, opset: int = OPSET, atol: float = ATOL,
                          rtol: float = RTOL, **_: Any) -> dict:
    from wam.plan.diffusion import CHECKPOINT_CONFIG, ProposalModel

    model = ProposalModel.load(run, device="cpu")
    model.net.eval()
    x, k, height, cond = _real_proposal_inputs(model, samples)
    tmp = _staging(out)
    try:
        module = _Denoiser(model.net).eval()
        example = tuple(torch.from_numpy(a[:2]) for a in (x, k, height, cond))
        names = ["x", "k", "height_m", "cond"]
        with _traceable_gradient():
            export_onnx_graph(module, example, tmp / DENOISER_ONNX, inputs=names, outputs=["eps"],
                              opset=opset)
        with torch.inference_mode():
            ref = module(*(torch.from_numpy(a) for a in (x, k, height, cond))).numpy()
        (got,) = _ort_session(tmp / DENOISER_ONNX).run(None, dict(zip(names, (x, k, height, cond),
                                                                      strict=True)))
        check = {"samples": len(x), "terrain": "MinSlope validation piles", "atol": atol, "rtol": rtol,
                 "backend": "onnxruntime CPU",
                 "max_abs_err_eps": _compare("eps", got, ref, atol=atol, rtol=rtol)}
        shutil.copy2(run / CHECKPOINT_CONFIG, tmp / CHECKPOINT_CONFIG)
        cells = model.config.cells
        manifest = {
            "kind": "proposal", "format": "onnx", "source": os.fspath(run), "opset": int(opset),
            "files": {"onnx": DENOISER_ONNX, "config": CHECKPOINT_CONFIG},
            "inputs": {"x": ["batch", 7], "k": ["batch"], "height_m": ["batch", cells, cells],
                       "cond": ["batch", 2]},
            "outputs": {"eps": ["batch", 7]},
            "check": check, "versions": _versions(),
        }
        return _publish(tmp, out, manifest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


# --------------------------------------------------------------------------------- TensorRT
def tensorrt_missing() -> str | None:
    """What TensorRT export or timing lacks on this machine, or None when it can run."""
    missing = []
    try:
        import tensorrt  # noqa: F401
    except ImportError:
        missing.append("the tensorrt wheel (pip install tensorrt)")
    if not torch.cuda.is_available():
        missing.append("a CUDA GPU")
    return " and ".join(missing) if missing else None


def _shape_profile(inputs: dict[str, list], batch: int) -> dict[str, tuple[int, ...]]:
    return {name: tuple(batch if d == "batch" else int(d) for d in dims) for name, dims in inputs.items()}


def build_tensorrt_engine(onnx_path: Path, inputs: dict[str, list], *, fp16: bool, max_batch: int) -> bytes:
    """A serialized TensorRT engine of an ONNX file, for batches 1 to ``max_batch`` (``inputs``: name ->
    dims with ``"batch"`` for the batch axis)."""
    import tensorrt as trt

    logger = trt.Logger(trt.Logger.WARNING)
    builder = trt.Builder(logger)
    flags = 0
    if hasattr(trt, "NetworkDefinitionCreationFlag") and hasattr(trt.NetworkDefinitionCreationFlag,
                                                                 "EXPLICIT_BATCH"):
        flags = 1 << int(trt.NetworkDefinitionCreationFlag.EXPLICIT_BATCH)  # TensorRT 8; implicit in 10
    network = builder.create_network(flags)
    parser = trt.OnnxParser(network, logger)
    if not parser.parse(onnx_path.read_bytes()):
        errors = "; ".join(str(parser.get_error(i)) for i in range(parser.num_errors))
        raise WamError(f"{onnx_path}: TensorRT cannot parse the graph: {errors}")
    config = builder.create_builder_config()
    if fp16:
        config.set_flag(trt.BuilderFlag.FP16)
    profile = builder.create_optimization_profile()
    lo, opt, hi = (_shape_profile(inputs, b) for b in (1, min(5, max_batch), max_batch))
    for name in inputs:
        profile.set_shape(name, lo[name], opt[name], hi[name])
    config.add_optimization_profile(profile)
    engine = builder.build_serialized_network(network, config)
    if engine is None:
        raise WamError(f"{onnx_path}: TensorRT could not build an engine (see its log above)")
    return bytes(engine)


class TensorRTForward:
    """A serialized TensorRT engine run on torch CUDA tensors: ``outputs = forward(**inputs)``.

    Args:
        engine: The serialized engine (``*.plan`` bytes).
        device: The CUDA device.
    """

    def __init__(self, engine: bytes, *, device: str | torch.device = "cuda"):
        import tensorrt as trt

        self.device = torch.device(device)
        self._runtime = trt.Runtime(trt.Logger(trt.Logger.WARNING))
        self.engine = self._runtime.deserialize_cuda_engine(engine)
        self.context = self.engine.create_execution_context()
        names = [self.engine.get_tensor_name(i) for i in range(self.engine.num_io_tensors)]
        is_input = {n: self.engine.get_tensor_mode(n) == trt.TensorIOMode.INPUT for n in names}
        self.inputs = [n for n in names if is_input[n]]
        self.outputs = [n for n in names if not is_input[n]]
        self._dtypes = {n: torch.from_numpy(np.zeros(0, trt.nptype(self.engine.get_tensor_dtype(n)))).dtype
                        for n in names}

    def __call__(self, **inputs: torch.Tensor) -> list[torch.Tensor]:
        for name in self.inputs:
            t = inputs[name].to(self.device, self._dtypes[name]).contiguous()
            inputs[name] = t
            self.context.set_input_shape(name, tuple(t.shape))
            self.context.set_tensor_address(name, t.data_ptr())
        outs = []
        for name in self.outputs:
            t = torch.empty(tuple(self.context.get_tensor_shape(name)), dtype=self._dtypes[name],
                            device=self.device)
            self.context.set_tensor_address(name, t.data_ptr())
            outs.append(t)
        stream = torch.cuda.current_stream(self.device)
        if not self.context.execute_async_v3(stream.cuda_stream):
            raise WamError("TensorRT execution failed")
        return outs


def _export_tensorrt(path: Path, out: Path, *, fp16: bool = False, max_batch: int = 64,
                     **options: Any) -> dict:
    missing = tensorrt_missing()
    if missing:
        raise InputError(f"--format tensorrt: this machine lacks {missing} "
                         "(--format onnx needs neither)")
    kind = path_kind(path)
    manifest = (_export_world_model_onnx if kind == "world-model" else _export_proposal_onnx)(
        path, out, **options)
    onnx_name = manifest["files"]["onnx"]
    engine_name = WORLD_MODEL_ENGINE if kind == "world-model" else DENOISER_ENGINE
    engine = build_tensorrt_engine(out / onnx_name, manifest["inputs"], fp16=fp16, max_batch=int(max_batch))
    # The engine against the ONNX check's reference: onnxruntime's outputs on a batch of up to max_batch.
    session = _ort_session(out / onnx_name)
    rng = np.random.default_rng(0)
    feeds = {}
    for name, dims in _shape_profile(manifest["inputs"], min(5, int(max_batch))).items():
        if name == "k":
            feeds[name] = rng.integers(0, 50, dims).astype(np.int64)
        else:
            feeds[name] = rng.standard_normal(dims).astype(np.float32)
    ref = session.run(None, feeds)
    got = TensorRTForward(engine)(**{k: torch.from_numpy(v) for k, v in feeds.items()})
    tol = 2e-2 if fp16 else 1e-3
    errs = {f"max_abs_err_{n}": _compare(f"TensorRT {n}", g.float().cpu().numpy(), r, atol=tol, rtol=tol)
            for n, g, r in zip(manifest["outputs"], got, ref, strict=True)}
    (out / engine_name).write_bytes(engine)
    manifest.update(format="tensorrt", precision="fp16" if fp16 else "fp32", max_batch=int(max_batch))
    manifest["files"]["engine"] = engine_name
    import tensorrt

    manifest["versions"]["tensorrt"] = tensorrt.__version__
    manifest["tensorrt_check"] = {"against": "onnxruntime CPU", "atol": tol, "rtol": tol,
                                  "inputs": "standard normal", **errs}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True))
    return manifest


register_exporter("world-model", "onnx", _export_world_model_onnx)
register_exporter("proposal", "onnx", _export_proposal_onnx)
register_exporter("world-model", "tensorrt", _export_tensorrt)
register_exporter("proposal", "tensorrt", _export_tensorrt)
