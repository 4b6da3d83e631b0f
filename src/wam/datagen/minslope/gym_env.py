"""``wam/MinSlope-v0``: the MinSlope depletion task as a gymnasium environment (the SAC baseline).

Observation (231 values in [-1, 1]): the 15 x 15 block-mean height map of Omega (4 m blocks), then the
pile-peak x, y and height, the bulk density, the cohesion and the remaining-volume ratio; every
input is clipped to its physical range (:data:`OBS_RANGES`) and scaled linearly to [-1, 1].
Internal friction, wall friction and velocity drag act on the dynamics but are not observed.

Reward (paper eq. sacreward), per scoop with loaded volume V, capacity C, drive energy E [J], maximum
absolute pitch theta and roll phi [deg] and maximum slip u::

    r_dyn = V - 0.10 u - 2e-8 E - 8e-4 ([theta - 12]_+^2 + [phi - 10]_+^2)
    r     = V / C - 0.08 - 0.15 [V < 0.25] + 2 [rho_{t+1} < 0.10] + 0.10 r_dyn / C

An episode terminates when the remaining volume is at most 10 % of the initial one and is truncated
at 1600 scoops (``spec.max_episode_steps``). ``reset`` draws a geometry and material from the 24
training geometries x 4 materials (or takes ``options={"pile": ..., "material": ...}``).

``render_mode="rgb_array"`` renders the 300 x 300 height map of Omega (x to the right, y up) with the
cells the last scoop changed tinted red and its approach line (entry point to the end of the cut) in
white, for ``gymnasium.wrappers.RecordVideo``.

Making it: ``gymnasium.make("wam/MinSlope-v0")`` once this module is imported (``import
wam.datagen.minslope.gym_env``), or without an import through gymnasium's module prefix,
``gymnasium.make("wam.datagen.minslope.gym_env:wam/MinSlope-v0")``. The package also declares a
``gymnasium.envs`` entry point (:func:`register_envs`), which gymnasium releases with plugin loading
(0.26 to 0.29) call at ``import gymnasium``; gymnasium 1.x no longer reads that group.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from wam.datagen.minslope.env import MinSlopeEnv
from wam.datagen.minslope.piles import training_configurations
from wam.geometry.action import ACTION_DIM

__all__ = [
    "ENV_ID", "OBS_DIM", "OBS_RANGES", "MinSlopeGymEnv", "observation_of", "register_envs", "render_terrain",
    "sac_reward",
]

ENV_ID = "wam/MinSlope-v0"
MAX_SCOOPS = 1600
MAP_CELLS = 15
RENDER_MAX_HEIGHT_M = 15.0  # colour scale of the rendered height map (the observation's height range)
OBS_DIM = MAP_CELLS * MAP_CELLS + 6
# Physical ranges the observation is clipped to before scaling to [-1, 1].
OBS_RANGES: dict[str, tuple[float, float]] = {
    "height_m": (0.0, 15.0),
    "peak_x_m": (0.0, 60.0),
    "peak_y_m": (0.0, 60.0),
    "peak_height_m": (0.0, 15.0),
    "bulk_density_kg_m3": (1400.0, 2500.0),
    "cohesion_pa": (0.0, 5000.0),
    "remaining_ratio": (0.0, 1.0),
}


def _scale(v, lo_hi):
    lo, hi = lo_hi
    return 2.0 * (np.clip(v, lo, hi) - lo) / (hi - lo) - 1.0


def observation_of(env: MinSlopeEnv) -> np.ndarray:
    """The 231-D SAC observation of a :class:`MinSlopeEnv`'s current state (float32, in [-1, 1])."""
    z = env.heights
    nx, ny = z.shape
    bx, by = nx // MAP_CELLS, ny // MAP_CELLS
    coarse = z[: bx * MAP_CELLS, : by * MAP_CELLS].reshape(MAP_CELLS, bx, MAP_CELLS, by).mean(axis=(1, 3))
    k = int(np.argmax(z))
    i, j = divmod(k, ny)
    res = 60.0 / nx
    m = env.material
    ctx = np.array(
        [
            _scale((i + 0.5) * res, OBS_RANGES["peak_x_m"]),
            _scale((j + 0.5) * res, OBS_RANGES["peak_y_m"]),
            _scale(float(z[i, j]), OBS_RANGES["peak_height_m"]),
            _scale(m.bulk_density_kg_m3, OBS_RANGES["bulk_density_kg_m3"]),
            _scale(m.cohesion_pa, OBS_RANGES["cohesion_pa"]),
            _scale(env.remaining_ratio, OBS_RANGES["remaining_ratio"]),
        ]
    )
    return np.concatenate([_scale(coarse, OBS_RANGES["height_m"]).ravel(), ctx]).astype(np.float32)


def sac_reward(
    volume_m3: float, diagnostics: dict, remaining_ratio_after: float, capacity_m3: float
) -> float:
    """The paper's per-scoop SAC reward (eq. sacreward)."""
    pitch = max(diagnostics["max_pitch_deg"] - 12.0, 0.0)
    roll = max(diagnostics["max_roll_deg"] - 10.0, 0.0)
    r_dyn = (
        volume_m3
        - 0.10 * diagnostics["max_slip"]
        - 2e-8 * diagnostics["drive_energy_J"]
        - 8e-4 * (pitch**2 + roll**2)
    )
    return float(
        volume_m3 / capacity_m3
        - 0.08
        - 0.15 * (volume_m3 < 0.25)
        + 2.0 * (remaining_ratio_after < 0.10)
        + 0.10 * r_dyn / capacity_m3
    )


def render_terrain(env: MinSlopeEnv, last=None, *, tau_h_m: float = 0.02) -> np.ndarray:
    """RGB ``(ny, nx, 3)`` uint8 picture of the height map (x right, y up), with the last scoop.

    Args:
        env: The simulator.
        last: The last :class:`~wam.datagen.minslope.env.ScoopResult`, or None.
        tau_h_m: Cells whose height changed by at least this much in the last scoop are tinted red [m].
    """
    from matplotlib import colormaps

    z = env.heights
    rgb = colormaps["viridis"](np.clip(z / RENDER_MAX_HEIGHT_M, 0.0, 1.0))[..., :3]
    if last is not None:
        changed = np.abs(last.post.z - last.pre.z) >= tau_h_m
        rgb[changed] = 0.4 * rgb[changed] + 0.6 * np.array([0.9, 0.1, 0.1])
        res = 60.0 / z.shape[0]
        start, end = np.asarray(last.plan.e_xy, float), np.asarray(last.plan.c_xy, float)
        for t in np.linspace(0.0, 1.0, 2 * z.shape[0]):
            i, j = ((start + t * (end - start)) / res).astype(int)
            if 0 <= i < z.shape[0] and 0 <= j < z.shape[1]:
                rgb[i, j] = 1.0
    # Arrays are [x, y]: rows of the picture are y, from the top (largest y) down.
    return (rgb.transpose(1, 0, 2)[::-1] * 255).astype(np.uint8)


class MinSlopeGymEnv(gym.Env):
    """Gymnasium wrapper of :class:`MinSlopeEnv` with the SAC observation, reward and termination.

    Args:
        max_scoops: Truncation limit (paper: 1600).
        residual_threshold: Success threshold on the remaining ratio (paper: 0.10).
        configurations: (pile, material) pairs reset draws from (default: 24 geometries x 4 materials).
        render_mode: None or ``"rgb_array"`` (:func:`render_terrain`).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, *, max_scoops: int = MAX_SCOOPS, residual_threshold: float = 0.10, configurations=None,
                 render_mode: str | None = None):
        super().__init__()
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.max_scoops = int(max_scoops)
        self.residual_threshold = float(residual_threshold)
        self.configurations = (
            list(configurations) if configurations is not None else training_configurations()
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(OBS_DIM,), dtype=np.float32)
        self.sim: MinSlopeEnv | None = None
        self._last = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "pile" in options and "material" in options:
            pile, material = options["pile"], options["material"]
        else:
            pile, material = self.configurations[int(self.np_random.integers(len(self.configurations)))]
        episode_seed = int(options.get("episode_seed", self.np_random.integers(0, 2**31 - 1)))
        self.sim = MinSlopeEnv(
            pile,
            material,
            seed=episode_seed,
            max_scoops=self.max_scoops,
            residual_threshold=self.residual_threshold,
        )
        self._last = None
        return observation_of(self.sim), {"pile": pile.name, "material": material.name}

    def step(self, action):
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(ACTION_DIM), -1.0, 1.0)
        res = self.sim.step(a)
        self._last = res
        reward = sac_reward(res.volume_m3, res.diagnostics, res.remaining_ratio, self.sim.capacity_m3)
        terminated = bool(res.success)
        truncated = bool(res.done and not res.success)
        info = {
            "volume_m3": res.volume_m3,
            "remaining_ratio": res.remaining_ratio,
            "success": res.success,
            "scoop_index": self.sim.scoop_index,
            **{
                k: res.diagnostics[k]
                for k in ("drive_energy_J", "max_pitch_deg", "max_roll_deg", "max_slip", "swept_volume_m3")
            },
        }
        return observation_of(self.sim), reward, terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.sim is None:
            raise RuntimeError("call reset() before render()")
        return render_terrain(self.sim, self._last)


def register_envs() -> None:
    """Register ``wam/MinSlope-v0`` with gymnasium (idempotent; the ``gymnasium.envs`` entry point)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=f"{__name__}:MinSlopeGymEnv", max_episode_steps=MAX_SCOOPS)


register_envs()
