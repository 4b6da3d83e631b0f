"""A world model exported to ONNX (``wam export RUN --format onnx``), run by onnxruntime.

:class:`OnnxWorldModel` has the :class:`~wam.train.checkpoint.WorldModel` interface the planner uses
(``predict(inputs)``, ``config``, ``norm``), so ``wam plan evaluate --world-model EXPORT_DIR`` ranks
candidates with the exported graph; :func:`load_world_model` picks the backend from what the folder
holds. Inputs are normalized by the same :func:`~wam.datasets.torch_dataset.normalize_inputs` as in
training and in the torch predictor.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from wam.datasets.torch_dataset import Normalization, channel_indices, normalize_inputs, prediction_inputs
from wam.errors import InputError
from wam.train.config import TrainConfig

__all__ = ["EXPORT_MANIFEST", "OnnxWorldModel", "is_export_folder", "load_world_model"]

EXPORT_MANIFEST = "export.json"


def is_export_folder(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a world-model export folder (has an ``export.json``)."""
    return (Path(path) / EXPORT_MANIFEST).is_file()


def _providers(device: str) -> list[str]:
    import onnxruntime as ort

    have = ort.get_available_providers()
    if device.startswith("cuda") or (device == "auto" and "CUDAExecutionProvider" in have):
        if "CUDAExecutionProvider" not in have:
            raise InputError("device cuda: this onnxruntime has no CUDA provider "
                             "(pip install onnxruntime-gpu)")
        return ["CUDAExecutionProvider", "CPUExecutionProvider"]
    return ["CPUExecutionProvider"]


class OnnxWorldModel:
    """A world-model export run by onnxruntime: numpy maps in, physical predictions out.

    Args:
        export_dir: A folder written by ``wam export RUN --format onnx`` (``world_model.onnx``,
            ``config.json``, ``norm.json``, ``export.json``).
        device: ``"cpu"``, ``"cuda"`` (onnxruntime's CUDA provider) or ``"auto"``.
        threads: onnxruntime intra-op threads; default torch's thread count (1 in planner workers).
    """

    def __init__(self, export_dir: str | os.PathLike, *, device: str = "cpu", threads: int | None = None):
        try:
            import onnxruntime as ort
        except ImportError as err:
            raise InputError("an ONNX world model needs onnxruntime: pip install 'wam[export]'") from err
        root = Path(export_dir)
        try:
            manifest = json.loads((root / EXPORT_MANIFEST).read_text())
            files = manifest["files"]
            if manifest.get("kind") != "world-model":
                raise ValueError(f"it is a {manifest.get('kind')} export, not a world model")
            self.config, _ = TrainConfig.load(root / files["config"])
            self.norm = Normalization.from_dict(json.loads((root / files["norm"]).read_text()))
            onnx_path = root / files["onnx"]
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise InputError(f"{root}: not a readable world-model export ({err})") from err
        self.manifest = manifest
        self.channels = channel_indices(self.config.inputs)
        if threads is None:
            import torch

            threads = torch.get_num_threads()
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = max(1, int(threads))
        try:
            self.session = ort.InferenceSession(os.fspath(onnx_path), opts, providers=_providers(str(device)))
        except Exception as err:  # onnxruntime raises its own exception types for bad or missing files
            raise InputError(f"{onnx_path}: onnxruntime cannot load the graph ({err})") from err
        self.device = "cuda" if self.session.get_providers()[0].startswith("CUDA") else "cpu"
        self._host: dict[tuple[int, int], np.ndarray] = {}

    @classmethod
    def load(cls, export_dir: str | os.PathLike, device: str = "cpu") -> OnnxWorldModel:
        return cls(export_dir, device=device)

    @property
    def graph_status(self) -> str:
        return f"onnxruntime {self.session.get_providers()[0]}"

    def predict_normalized(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Graph outputs ``(delta_h / s_H [B,R,R], V / s_V [B])`` for normalized inputs ``[B,C,R,R]``."""
        dh, vol = self.session.run(None, {"x": np.ascontiguousarray(x, dtype=np.float32)})
        return dh, vol.reshape(-1)

    def predict(self, inputs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Predict a batch of candidates, as :meth:`wam.train.checkpoint.WorldModel.predict`.

        Returns:
            ``(delta_h_m [B,R,R], volume_m3 [B])``; delta_h is NaN on invalid cells.
        """
        height, normals, sweep, dig, valid = prediction_inputs(inputs)
        key = (height.shape[0], height.shape[-1])
        if key not in self._host:
            self._host[key] = np.empty((key[0], len(self.channels), key[1], key[1]), dtype=np.float32)
        host = normalize_inputs(height, normals, sweep, dig, valid, norm=self.norm, channels=self.channels,
                                source="world model inputs", out=self._host[key])
        dh_n, vol_n = self.predict_normalized(host)
        dh = dh_n * np.float32(self.norm.s_h_m)
        vol = vol_n * np.float32(self.norm.s_v_m3)
        dh[~valid.astype(bool)] = np.nan
        return dh, vol


def load_world_model(path: str | os.PathLike, *, device: str = "auto"):
    """A world model from a run folder (torch :class:`~wam.train.checkpoint.WorldModel`) or an ONNX
    export folder (:class:`OnnxWorldModel`, on the CPU unless ``device`` names CUDA)."""
    if is_export_folder(path):
        return OnnxWorldModel(path, device="cpu" if str(device) == "auto" else str(device))
    from wam.train.checkpoint import WorldModel

    return WorldModel.load(path, device=device)
