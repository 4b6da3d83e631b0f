"""Repose-angle calibration of the sphere materials: slump a steep cone of spheres, fit the settled flank.

The protocol of the MPM domain (:mod:`wam.datagen.mpm.calibrate`, whose cone starts at 45 degrees): a
cone of ``height_m`` with a 50 degree flank, filled with spheres, slumps on the ground and settles (no
bucket, no walls); the flank angle is the least-squares slope of the top surface over the cells between
20 % and 80 % of the settled peak height. Measured at rest: after a second of slumping the cone is
stepped until 99 % of its spheres are slower than ``rest_speed_m_s`` (5 mm/s; the rest are single
spheres rattling on the flank) or ``settle_s`` have passed; a cone that never meets the test is reported
as not at rest.

    python -m wam.datagen.pybullet.calibrate 0 0.1 0.2 0.4      # the table of REPOSE_CALIBRATION
    python -m wam.datagen.pybullet.calibrate --presets           # every preset as used
    python -m wam.datagen.pybullet.calibrate --presets --iterations 30      # Bullet's creep (docs/chrono.md)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from wam.datagen.repose import cone_terrain, flank_angle_deg
from wam.geometry.bucket import DEFAULT_BUCKET

from .materials import PYBULLET_PRESETS, SOLVER_ITERATIONS, SphereMaterial
from .scene import SphereScene

__all__ = ["ReposeMeasurement", "measure_repose_angle"]


@dataclass(frozen=True)
class ReposeMeasurement:
    rolling_friction: float
    angle_deg: float
    settle_time_s: float
    spheres: int
    peak_height_m: float
    at_rest: bool  # the rest test was met (else the angle is the one after settle_s)
    solver_iterations: int


def measure_repose_angle(material: SphereMaterial, *, radius_m: float = 0.18, spread: float = 0.1,
                         height_m: float = 3.0, flank_deg: float = 50.0, dt_s: float = 1 / 60,
                         settle_s: float = 12.0, rest_speed_m_s: float = 0.005,
                         solver_iterations: int = SOLVER_ITERATIONS,
                         seed: int = 0) -> ReposeMeasurement:
    """Slump a cone of ``material`` spheres and return its flank angle at rest (see the module doc)."""
    terrain = cone_terrain(height_m=height_m, flank_deg=flank_deg, resolution_m=radius_m)
    scene = SphereScene(terrain, material=material, radius_m=radius_m, spread=spread, dt_s=dt_s,
                        bucket=DEFAULT_BUCKET, seed=seed, walls=False, solver_iterations=solver_iterations)
    try:
        scene.step(round(1.0 / dt_s))  # at least a second of slumping before the rest test
        t = scene.settle(max_time_s=settle_s, speed_m_s=rest_speed_m_s, check_every=round(0.5 / dt_s),
                         quantile=0.99)
        at_rest = t < settle_s - 1e-9
        pts = scene.positions()
    finally:
        scene.close()
    angle = flank_angle_deg(pts, spacing_m=2 * radius_m)
    return ReposeMeasurement(material.rolling_friction, angle, 1.0 + t, len(pts),
                             float(pts[:, 2].max() + radius_m), at_rest, int(solver_iterations))


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m wam.datagen.pybullet.calibrate",
                                 description="settled repose angle of slumped sphere cones (docs/chrono.md)")
    ap.add_argument("rolling", nargs="*", type=float, help="rolling-friction coefficients to measure")
    ap.add_argument("--presets", action="store_true", help="measure every preset as used instead")
    ap.add_argument("--friction", type=float, default=None, help="sliding friction (default: the presets')")
    ap.add_argument("--radius", type=float, default=0.18, help="mean sphere radius [m]")
    ap.add_argument("--iterations", type=int, default=SOLVER_ITERATIONS,
                    help="contact solver iterations per step")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    base = PYBULLET_PRESETS["dry_sand"]
    if args.friction is not None:
        base = replace(base, friction=args.friction)
    runs = list(PYBULLET_PRESETS.values()) if args.presets else \
        [replace(base, name=f"rolling {mu:g}", rolling_friction=float(mu)) for mu in args.rolling]
    for mat in runs:
        m = measure_repose_angle(mat, radius_m=args.radius, seed=args.seed, solver_iterations=args.iterations)
        rest = f"{'at rest' if m.at_rest else 'NOT at rest'} after {m.settle_time_s:.1f} s"
        print(f"{mat.name}: friction {mat.friction:.2f} rolling {m.rolling_friction:.3f}  angle "
              f"{m.angle_deg:5.1f} deg (target {mat.repose_angle_deg:.0f})  peak {m.peak_height_m:.2f} m  "
              f"{rest} ({m.spheres} spheres, {m.solver_iterations} iterations)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
