"""The docs' scoop picture: before, after and delta_h of one MPM scoop into a dry-sand bench.

``python -m wam.datagen.mpm.picture docs/img/mpm_scoop.png`` simulates one scoop along the MPM
domain's path (:data:`~wam.datagen.particle_paths.LEVEL_CROWD_STYLE`) on the CPU (about a minute at
``COARSE``) and writes the three panels with the lip's path dashed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from wam.datagen.particle_paths import LEVEL_CROWD_STYLE, particle_scoop_path
from wam.geometry.bucket import Bucket
from wam.geometry.grid import HeightGrid

from .materials import MPM_PRESETS
from .scene import MpmScene
from .scoop import ScoopOutcome, run_scoops
from .settings import COARSE

__all__ = ["bench_terrain", "scoop_picture", "simulate_picture_scoop"]


def bench_terrain(*, height_m: float = 2.0, repose_deg: float = 34.0, back_m: float = 2.5,
                  width_m: float = 5.0, resolution_m: float = 0.2) -> tuple[HeightGrid, np.ndarray]:
    """A bench of ``height_m`` with a repose-angle face towards +x, and its face anchor (world, m)."""
    face_x = back_m + height_m / math.tan(math.radians(repose_deg))
    nx, ny = round((face_x + 3.0) / resolution_m), round(width_m / resolution_m)
    xs = (np.arange(nx) + 0.5) * resolution_m
    z = np.clip(math.tan(math.radians(repose_deg)) * (face_x - xs), 0.0, height_m)[:, None] * np.ones((1, ny))
    return HeightGrid(z, 0.0, 0.0, resolution_m), np.array([face_x - 0.5, 0.5 * width_m])


def simulate_picture_scoop(*, seed: int = 3) -> tuple[ScoopOutcome, int]:
    """One scoop (4.5 m cut cap, 0.48 m depth) into :func:`bench_terrain`, and the particle count."""
    from wam.datagen.particle_piles import trim_approach

    terrain, anchor = bench_terrain()
    bucket = Bucket()
    a = np.zeros(7)
    a[3], a[4] = 1.0, 0.6
    path = particle_scoop_path(terrain, a, anchor_xy=anchor, bucket=bucket, style=LEVEL_CROWD_STYLE)
    scene = MpmScene([terrain], material=MPM_PRESETS["dry_sand"], settings=COARSE, bucket=bucket, seed=seed,
                     walls=True)
    scene.settle(max_time_s=0.5, min_time_s=0.5)
    # Settle until the spill from the lifting bucket has landed (a shorter settle draws it mid-air).
    (out,) = run_scoops(scene, [trim_approach(path.trajectory)], [terrain], settle_s=3.0)
    out.trajectory = path.trajectory
    return out, scene.particle_count


def scoop_picture(outcome: ScoopOutcome, path: Path, *, title: str = "") -> None:
    """Write the before / after / delta_h panels of ``outcome`` to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pre, post = outcome.pre, outcome.post
    ext = [pre.y0_m, pre.y0_m + pre.shape[1] * pre.resolution_m, pre.x0_m,
           pre.x0_m + pre.shape[0] * pre.resolution_m]
    dz = post.z - pre.z
    lim = float(np.nanmax(np.abs(dz))) or 1.0
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.4), constrained_layout=True)
    vmax = float(np.nanmax(pre.z))
    for ax, field, name, kw in (
        (axes[0], pre.z, "before [m]", {"cmap": "viridis", "vmin": 0.0, "vmax": vmax}),
        (axes[1], post.z, "after [m]", {"cmap": "viridis", "vmin": 0.0, "vmax": vmax}),
        (axes[2], dz, "delta_h [m]", {"cmap": "RdBu", "vmin": -lim, "vmax": lim}),
    ):
        im = ax.imshow(field, origin="lower", extent=ext, aspect="equal", **kw)
        if outcome.trajectory is not None:
            lip = outcome.trajectory.lip_xyz
            ax.plot(lip[:, 1], lip[:, 0], "k--", lw=1.0)
        ax.set_title(name)
        ax.set_xlabel("y [m]")
        fig.colorbar(im, ax=ax, shrink=0.8)
    axes[0].set_ylabel("x [m] (loader comes from +x)")
    if title:
        fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":  # python -m wam.datagen.mpm.picture docs/img/mpm_scoop.png
    import sys
    import time

    t = time.time()
    oc, n = simulate_picture_scoop()
    cap = Bucket().heaped_capacity_m3
    title = (f"dry sand, 2 m bench, {n} particles at 0.2 m: loaded {oc.loaded_volume_m3:.2f} m^3 "
             f"(fill {oc.loaded_volume_m3 / cap:.2f}), {oc.removed_particles} particles removed")
    scoop_picture(oc, Path(sys.argv[1] if len(sys.argv) > 1 else "docs/img/mpm_scoop.png"), title=title)
    print(title, f"({time.time() - t:.0f} s wall)")
