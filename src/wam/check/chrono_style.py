"""The pybullet sphere simulator's physical checks (the source of `wam generate chrono-style`): the
repose angle at rest of slumped cones, and the closure of the converted samples on their loads; see
:mod:`wam.check.physics`.

A 3 m cone with a 50-degree flank, of spheres of radius 0.18 m (10 % spread), slumps on the ground;
after a second it is stepped until 99 % of its spheres are slower than 5 mm/s, for at most 12 s
(:func:`wam.datagen.pybullet.calibrate.measure_repose_angle`). It passes at rest within 2 degrees of
the preset's angle.

Closure: one episode is simulated into Chrono::GPU files and converted by ``wam convert chrono``
(the chain a Chrono user's files go through); each sample's delta_h over its ROI, times the cell
area, must be its loaded volume within 5 % with the default bank-volume maps. The top surface of
the same frames is given beside it.
"""

from __future__ import annotations

from wam.check.physics import CheckRow, register

__all__: list[str] = []

DOMAIN = "chrono-style"
REPOSE_TOLERANCE_DEG = 2.0
CLOSURE_TOLERANCE = 0.05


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


@register(DOMAIN)
def sample_closure(size: str) -> list[CheckRow]:
    """One episode's samples, converted from its files: map drop over loaded volume, scoop by scoop."""
    import tempfile
    from pathlib import Path

    import numpy as np
    import yaml

    from wam.adapters.chrono import convert_chrono
    from wam.datagen.pybullet.episode import SimConfig
    from wam.datagen.pybullet.generate import PROFILE_NAME, generate_chrono_style
    from wam.schemas.store import SampleStore

    config, scoops = (SimConfig(radius_m=0.3, spread=0.0, section_m=8.0), 2) if size == "small" else \
        (SimConfig(spread=0.0), 4)
    case = f"episode 0 of seed 0, {scoops} scoops, radius {config.radius_m} m, gpu-csv files, ROI-10 samples"
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp) / "runs"
        generate_chrono_style(runs, episodes=1, scoops=scoops, config=config, seed=0, log=lambda _m: None)
        profile = yaml.safe_load((runs / PROFILE_NAME).read_text())
        ratios = {}
        for surface in ("bank_volume", "top"):
            profile.setdefault("heightmap", {})["surface"] = surface
            path = Path(tmp) / f"{surface}.yaml"
            path.write_text(yaml.safe_dump(profile))
            convert_chrono(runs, out=Path(tmp) / surface, profile=path)
            store = SampleStore.open(Path(tmp) / surface)
            drop = -np.nansum(store.read("delta_h"), axis=(1, 2)) * store.resolution_m**2
            ratios[surface] = drop / store.read("volume")
    bank, top = ratios["bank_volume"], ratios["top"]
    return [CheckRow(
        "label closure: sample delta_h / loaded volume", DOMAIN, f"{case}, bank-volume maps (the default)",
        f"per scoop {', '.join(f'{r:.3f}' for r in bank)}; top surface {', '.join(f'{r:.2f}' for r in top)}",
        f"1 +- {CLOSURE_TOLERANCE}, every scoop", bool(np.all(np.abs(bank - 1.0) <= CLOSURE_TOLERANCE)),
        float(np.median(bank)),
    )]
