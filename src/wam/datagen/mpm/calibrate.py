"""Repose-angle calibration: slump a steep cone of particles, measure the settled flank angle.

Protocol (docs/mpm.md): a cone of ``height_m`` with a 50 degree flank, steeper than the repose
angles of the presets, stands on the rough ground plane; it slumps and settles (no bucket). The top surface
is the highest particle top (z + s/2) in each ``spacing`` cell; the flank angle is the least-squares
slope of top height against distance from the pile axis over the cells between 20 % and 80 % of the
settled peak height (the rounded crest and the toe are left out).
"""

from __future__ import annotations

from dataclasses import dataclass

from wam.datagen.repose import cone_terrain, flank_angle_deg

from .materials import MpmMaterial
from .scene import MpmScene
from .settings import COARSE, SolverSettings

__all__ = ["ReposeMeasurement", "measure_repose_angle"]


@dataclass(frozen=True)
class ReposeMeasurement:
    friction: float
    angle_deg: float
    settle_time_s: float
    particles: int
    peak_height_m: float


def measure_repose_angle(material: MpmMaterial, *, settings: SolverSettings = COARSE, height_m: float = 3.0,
                         flank_deg: float = 50.0, settle_s: float = 4.0, device: str = "cpu",
                         seed: int = 0) -> ReposeMeasurement:
    """Slump a cone of ``material`` (initial flank ``flank_deg``) and return its settled flank angle."""
    terrain = cone_terrain(height_m=height_m, flank_deg=flank_deg, resolution_m=settings.spacing_m / 2)
    scene = MpmScene([terrain], material=material, settings=settings, bucket=None, device=device, seed=seed)
    t = scene.settle(max_time_s=settle_s, min_time_s=1.5)
    pts = scene.positions(0)
    angle = flank_angle_deg(pts, spacing_m=settings.spacing_m)
    return ReposeMeasurement(material.friction, angle, t, len(pts), float(pts[:, 2].max()))


def calibration_table(frictions, *, base: MpmMaterial, settings: SolverSettings = COARSE,
                      height_m: float = 3.0, device: str = "cpu") -> list[ReposeMeasurement]:
    """Measure :func:`measure_repose_angle` for each Newton ``friction`` (the docs' table)."""
    from dataclasses import replace

    return [measure_repose_angle(replace(base, friction=float(mu)), settings=settings, height_m=height_m,
                                 device=device) for mu in frictions]


def _main(argv=None) -> int:
    import argparse
    from dataclasses import replace

    from .materials import MPM_PRESETS

    ap = argparse.ArgumentParser(prog="python -m wam.datagen.mpm.calibrate",
                                 description="settled repose angle of slumped cones (docs/mpm.md)")
    ap.add_argument("frictions", nargs="*", type=float, help="Newton frictions to measure (the table)")
    ap.add_argument("--material", default="dry_sand", choices=sorted(MPM_PRESETS),
                    help="preset whose density and cohesion the table uses")
    ap.add_argument("--presets", action="store_true", help="measure every preset as used instead")
    ap.add_argument("--spacing", type=float, default=COARSE.spacing_m, help="particle spacing [m]")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    settings = COARSE.with_(spacing_m=args.spacing)
    if args.presets:
        runs = list(MPM_PRESETS.values())
    else:
        base = MPM_PRESETS[args.material]
        runs = [replace(base, friction=float(mu)) for mu in args.frictions]
    for mat in runs:
        m = measure_repose_angle(mat, settings=settings, device=args.device, seed=args.seed)
        print(f"{mat.name}: friction {m.friction:.3f}  cohesion {mat.cohesion_pa:.0f} Pa  "
              f"angle {m.angle_deg:5.1f} deg (preset {mat.repose_angle_deg:.0f})"
              f"  peak {m.peak_height_m:.2f} m  "
              f"settled in {m.settle_time_s:.1f} s  ({m.particles} particles)", flush=True)
    return 0


if __name__ == "__main__":  # python -m wam.datagen.mpm.calibrate [--material NAME] MU... | --presets
    raise SystemExit(_main())
