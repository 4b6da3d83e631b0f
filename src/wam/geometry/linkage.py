"""Loader linkage: boom and bucket angles to cutting-edge points, through a MuJoCo MJCF model.

The linkage lives in ``loader.xml`` beside this module (its comment documents the frames, the joint
conventions and the dimensions). :class:`LoaderDims` reads the defaults from that file; a log
profile's ``kinematics:`` section overrides any of them, and the model is rebuilt with the new
dimensions. Forward kinematics runs MuJoCo's ``mj_kinematics``; the closed-form inverse (used by the
sensor simulator to drive the loader along a bucket path) is checked against it in the tests.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, fields, replace
from importlib import resources

import mujoco
import numpy as np

from wam.errors import InputError

__all__ = ["LoaderDims", "LoaderKinematics"]


def _model_text() -> str:
    return resources.files("wam.geometry").joinpath("loader.xml").read_text()


def _vec(text: str) -> list[float]:
    return [float(v) for v in text.split()]


@dataclass(frozen=True)
class LoaderDims:
    """Linkage dimensions in base_link (the rear-axle centre) [m]; see ``loader.xml``.

    Attributes:
        boom_pivot_x_m: Boom pivot ahead of the rear axle.
        boom_pivot_z_m: Boom pivot above the rear axle centre.
        boom_length_m: Boom pivot to bucket pin.
        lip_x_m: Bucket pin to cutting-edge midpoint along the bucket floor.
        lip_z_m: Bucket pin to cutting-edge midpoint normal to the floor (negative: the lip is below).
        bucket_width_m: Width of the cutting edge.
        bucket_height_m: Height of the bucket's back wall above the lip (for self-filtering and occlusion).
    """

    boom_pivot_x_m: float
    boom_pivot_z_m: float
    boom_length_m: float
    lip_x_m: float
    lip_z_m: float
    bucket_width_m: float
    bucket_height_m: float = 1.1

    @classmethod
    def default(cls) -> LoaderDims:
        """The dimensions written in ``loader.xml``."""
        root = ET.fromstring(_model_text())
        boom = root.find(".//body[@name='boom']")
        bucket = root.find(".//body[@name='bucket']")
        lip = root.find(".//site[@name='lip']")
        left = root.find(".//site[@name='lip_left']")
        assert boom is not None and bucket is not None and lip is not None and left is not None
        px, _, pz = _vec(boom.get("pos", ""))
        lx, _, lz = _vec(lip.get("pos", ""))
        return cls(
            boom_pivot_x_m=px,
            boom_pivot_z_m=pz,
            boom_length_m=_vec(bucket.get("pos", ""))[0],
            lip_x_m=lx,
            lip_z_m=lz,
            bucket_width_m=2.0 * _vec(left.get("pos", ""))[1],
        )

    def overridden(self, overrides: dict[str, float], *, source: str = "log profile") -> LoaderDims:
        """These dimensions with ``overrides`` applied (keys are attribute names).

        Raises:
            InputError: An unknown key, or a dimension that cannot belong to a loader.
        """
        names = {f.name for f in fields(self)}
        for key in overrides:
            if key not in names:
                raise InputError(
                    f"{source}: kinematics.{key} is not a loader dimension ({', '.join(sorted(names))})"
                )
        dims = replace(self, **{k: float(v) for k, v in overrides.items()})
        for key in ("boom_length_m", "lip_x_m", "bucket_width_m", "bucket_height_m"):
            value = getattr(dims, key)
            if not 0.1 <= value <= 10.0:
                raise InputError(
                    f"{source}: kinematics.{key} = {value} m is not a loader dimension (0.1..10 m)"
                )
        return dims


class LoaderKinematics:
    """Forward and inverse kinematics of the boom-bucket linkage (MuJoCo model of ``loader.xml``)."""

    def __init__(self, dims: LoaderDims | None = None):
        self.dims = dims or LoaderDims.default()
        self.model = mujoco.MjModel.from_xml_string(self.mjcf())
        self.data = mujoco.MjData(self.model)
        self._boom_q = self.model.jnt_qposadr[
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "boom")
        ]
        self._bucket_q = self.model.jnt_qposadr[
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "bucket")
        ]
        self._sites = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, n)
            for n in ("lip", "lip_left", "lip_right")
        ]
        self._bucket_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "bucket")

    @classmethod
    def from_profile(cls, overrides: dict[str, float], *, source: str = "log profile") -> LoaderKinematics:
        return cls(LoaderDims.default().overridden(overrides, source=source))

    def mjcf(self) -> str:
        """The MJCF text of ``loader.xml`` with these dimensions written in."""
        d = self.dims
        root = ET.fromstring(_model_text())
        root.find(".//body[@name='boom']").set("pos", f"{d.boom_pivot_x_m} 0 {d.boom_pivot_z_m}")
        root.find(".//geom[@name='boom_arm']").set("fromto", f"0 0 0 {d.boom_length_m} 0 0")
        root.find(".//body[@name='bucket']").set("pos", f"{d.boom_length_m} 0 0")
        half = 0.5 * d.bucket_width_m
        for name, y in (("lip", 0.0), ("lip_left", half), ("lip_right", -half)):
            root.find(f".//site[@name='{name}']").set("pos", f"{d.lip_x_m} {y} {d.lip_z_m}")
        lo, hi = self.bucket_box()
        centre, size = 0.5 * (lo + hi), 0.5 * (hi - lo)
        shell = root.find(".//geom[@name='bucket_shell']")
        shell.set("pos", " ".join(f"{v:.6g}" for v in centre))
        shell.set("size", " ".join(f"{v:.6g}" for v in size))
        return ET.tostring(root, encoding="unicode")

    def bucket_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners of a box around the bucket, in the bucket frame (pin origin) [m]."""
        d = self.dims
        lo = np.array([-0.25, -0.5 * d.bucket_width_m - 0.05, d.lip_z_m - 0.05])
        hi = np.array([d.lip_x_m + 0.05, 0.5 * d.bucket_width_m + 0.05, d.lip_z_m + d.bucket_height_m])
        return lo, hi

    def forward(self, boom_rad: np.ndarray, bucket_rad: np.ndarray) -> dict[str, np.ndarray]:
        """Cutting-edge points and bucket pose in base_link for angle sequences of length N.

        Returns:
            ``lip``, ``lip_left``, ``lip_right``: ``(N, 3)`` [m]; ``pitch``: ``(N,)`` bucket pitch in
            base_link, positive tilting the lip down [rad]; ``pin``: ``(N, 3)`` bucket pin [m];
            ``bucket_rot``: ``(N, 3, 3)`` bucket-frame axes in base_link.
        """
        boom = np.atleast_1d(np.asarray(boom_rad, dtype=np.float64))
        bucket = np.atleast_1d(np.asarray(bucket_rad, dtype=np.float64))
        n = boom.size
        out = {k: np.empty((n, 3)) for k in ("lip", "lip_left", "lip_right", "pin")}
        out["bucket_rot"] = np.empty((n, 3, 3))
        m, dat = self.model, self.data
        for k in range(n):
            dat.qpos[self._boom_q] = boom[k]
            dat.qpos[self._bucket_q] = bucket[k]
            mujoco.mj_kinematics(m, dat)
            for name, sid in zip(("lip", "lip_left", "lip_right"), self._sites, strict=True):
                out[name][k] = dat.site_xpos[sid]
            out["pin"][k] = dat.xpos[self._bucket_body]
            out["bucket_rot"][k] = dat.xmat[self._bucket_body].reshape(3, 3)
        floor = out["bucket_rot"][:, :, 0]
        out["pitch"] = np.arctan2(-floor[:, 2], floor[:, 0])
        return out

    def inverse(
        self, lip_x_m: np.ndarray, lip_z_m: np.ndarray, pitch_rad: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Angles that put the lip at height ``lip_z_m`` (base_link) with bucket pitch ``pitch_rad``.

        The loader's planar linkage has two joints, so the lip height and the pitch fix the angles;
        the lip's forward position then fixes where the base must be: ``base_shift_m`` is how far the
        base must sit behind its current origin (``lip_x_m - reach``) for the lip to be at ``lip_x_m``.

        Raises:
            ValueError: The lip height is out of the boom's reach.
        """
        d = self.dims
        theta = -np.asarray(pitch_rad, dtype=np.float64)  # floor angle up from horizontal
        dx, dz = self._pin_to_lip(theta)
        pin_z = np.asarray(lip_z_m, dtype=np.float64) - dz
        s = (pin_z - d.boom_pivot_z_m) / d.boom_length_m
        if np.any(np.abs(s) > 1.0):
            raise ValueError("lip height out of the boom's reach")
        boom = np.arcsin(s)
        reach = d.boom_pivot_x_m + d.boom_length_m * np.cos(boom) + dx
        return {
            "boom": boom,
            "bucket": theta - boom,
            "reach_m": reach,
            "base_shift_m": np.asarray(lip_x_m, dtype=np.float64) - reach,
        }

    def joint_range_rad(self, name: str) -> tuple[float, float]:
        """The model's stops of joint ``name`` ("boom" or "bucket") [rad]."""
        lo, hi = self.model.joint(name).range
        return float(lo), float(hi)

    def lip_height_m(self, boom_rad: np.ndarray, pitch_rad: np.ndarray) -> np.ndarray:
        """Lip height in base_link with the boom at ``boom_rad`` and the bucket at pitch ``pitch_rad``
        (the closed form of :meth:`forward`'s ``lip`` z; :meth:`inverse` undoes it)."""
        d = self.dims
        _, dz = self._pin_to_lip(-np.asarray(pitch_rad, dtype=np.float64))
        return d.boom_pivot_z_m + d.boom_length_m * np.sin(np.asarray(boom_rad, dtype=np.float64)) + dz

    def _pin_to_lip(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bucket pin to lip, forward and up in base_link, with the floor ``theta`` up from horizontal."""
        d = self.dims
        return (d.lip_x_m * np.cos(theta) - d.lip_z_m * np.sin(theta),
                d.lip_x_m * np.sin(theta) + d.lip_z_m * np.cos(theta))

    def describe(self) -> dict[str, float]:
        return asdict(self.dims)
