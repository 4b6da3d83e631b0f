"""The pybullet sphere simulator's physical checks (the source of `wam generate chrono-style`): the
repose angle at rest of slumped cones; see :mod:`wam.check.physics`.

A 3 m cone with a 50-degree flank, of spheres of radius 0.18 m (10 % spread), slumps on the ground;
after a second it is stepped until 99 % of its spheres are slower than 5 mm/s, for at most 12 s
(:func:`wam.datagen.pybullet.calibrate.measure_repose_angle`). It passes at rest within 2 degrees of
the preset's angle.
"""

from __future__ import annotations

from wam.check.physics import CheckRow, register

__all__: list[str] = []

DOMAIN = "chrono-style"
REPOSE_TOLERANCE_DEG = 2.0


@register(DOMAIN)
def repose_at_rest(size: str) -> list[CheckRow]:
    """Cones of each preset (small: gravel) slump to the preset's angle and come to rest."""
    from wam.datagen.pybullet.calibrate import measure_repose_angle
    from wam.datagen.pybullet.materials import PYBULLET_PRESETS

    names = ["gravel"] if size == "small" else list(PYBULLET_PRESETS)
    rows = []
    for name in names:
        mat = PYBULLET_PRESETS[name]
        m = measure_repose_angle(mat)
        rest = f"at rest after {m.settle_time_s:.1f} s" if m.at_rest else \
            f"not at rest after {m.settle_time_s:.0f} s"
        ok = m.at_rest and abs(m.angle_deg - mat.repose_angle_deg) <= REPOSE_TOLERANCE_DEG
        rows.append(CheckRow(
            "repose angle at rest (cone slump)", DOMAIN,
            f"{name}, built at 50 deg, 3 m, radius 0.18 m, {m.solver_iterations} iterations, "
            f"{m.spheres} spheres",
            f"{m.angle_deg:.1f} deg, {rest}",
            f"{mat.repose_angle_deg:.0f} deg +- {REPOSE_TOLERANCE_DEG:.0f}, 99 % of spheres < 5 mm/s",
            bool(ok), m.angle_deg,
        ))
    return rows
