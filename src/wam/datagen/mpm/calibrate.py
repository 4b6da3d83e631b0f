"""Repose-angle calibration: slump a steep cone of particles, measure the flank angle at rest.

Protocol (docs/mpm.md): a cone of ``height_m`` with a ``flank_deg`` flank (45 degrees by default,
steeper than the repose angles of the presets) stands on the rough ground plane; it slumps (no
bucket) until it is at rest: every active particle slower than ``rest_speed_m_s`` (0.03 m/s),
checked every 0.25 s of simulated time after the first 1.5 s, within ``settle_s``. A pile that is
still moving then is reported as not at rest (:attr:`ReposeMeasurement.at_rest`), its angle a
snapshot. The top surface is the highest particle top (z + s/2) in each ``spacing`` cell; the flank
angle is the least-squares slope of top height against distance from the pile axis over the cells
between 20 % and 80 % of the settled peak height (the rounded crest and the toe are left out).
"""

from __future__ import annotations

from dataclasses import dataclass

from wam.datagen.repose import cone_terrain, flank_angle_deg

from .materials import MpmMaterial
from .scene import MpmScene
from .settings import COARSE, SolverSettings

__all__ = ["REST_SPEED_M_S", "ReposeMeasurement", "measure_repose_angle"]


REST_SPEED_M_S = 0.03  # a pile is at rest when every particle is slower than this [m/s]


@dataclass(frozen=True)
class ReposeMeasurement:
    """One slumped cone: its flank angle and whether it came to rest.

    Attributes:
        friction: Newton ``friction`` of the material.
        angle_deg: Flank angle of the top surface when the slump stopped (or at ``settle_s``) [deg].
        settle_time_s: Simulated time until rest, or ``settle_s`` when not at rest [s].
        particles: Particles in the cone.
        peak_height_m: Highest particle centre at the end [m].
        at_rest: Every particle slower than ``rest_speed_m_s`` at the end.
        max_speed_m_s: Fastest particle at the end [m/s].
        start_flank_deg: Flank angle the cone was built with [deg].
    """

    friction: float
    angle_deg: float
    settle_time_s: float
    particles: int
    peak_height_m: float
    at_rest: bool
    max_speed_m_s: float
    start_flank_deg: float


def measure_repose_angle(material: MpmMaterial, *, settings: SolverSettings = COARSE, height_m: float = 3.0,
                         flank_deg: float = 45.0, settle_s: float = 8.0,
                         rest_speed_m_s: float = REST_SPEED_M_S, device: str = "cpu",
                         seed: int = 0) -> ReposeMeasurement:
    """Slump a cone of ``material`` (initial flank ``flank_deg``) and return its flank angle at rest."""
    terrain = cone_terrain(height_m=height_m, flank_deg=flank_deg, resolution_m=settings.spacing_m / 2)
    scene = MpmScene([terrain], material=material, settings=settings, bucket=None, device=device, seed=seed)
    t = scene.settle(max_time_s=settle_s, speed_m_s=rest_speed_m_s, min_time_s=1.5)
    pts = scene.positions(0)
    speed = scene.max_speed_m_s()
    angle = flank_angle_deg(pts, spacing_m=settings.spacing_m)
    return ReposeMeasurement(material.friction, angle, t, len(pts), float(pts[:, 2].max()),
                             speed < rest_speed_m_s, speed, flank_deg)


# Options of the slump study (docs/mpm.md, "Slumping to the preset's angle"): ``--set NAME=VALUE``
# sets an MpmMaterial field (per-particle Newton attributes) or a SolverSettings field.
_MATERIAL_OPTIONS = ("friction", "viscosity_pa_s", "dilatancy", "hardening", "young_modulus_pa",
                     "numerical_cohesion_pa", "ground_friction")
_SETTINGS_OPTIONS = ("voxel_factor", "dt_s", "max_iterations", "strain_basis", "velocity_basis",
                     "transfer_scheme", "integration_scheme", "critical_fraction", "solver", "air_drag")


def _options(pairs: list[str]) -> tuple[dict, dict]:
    """``NAME=VALUE`` pairs split into material and settings changes (values typed by the field)."""
    from dataclasses import fields

    from wam.errors import InputError

    from .settings import SolverSettings

    types = {f.name: f.type for f in (*fields(MpmMaterial), *fields(SolverSettings))}
    material, settings = {}, {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep or name not in (*_MATERIAL_OPTIONS, *_SETTINGS_OPTIONS):
            raise InputError(f"--set {pair!r}: expected NAME=VALUE with NAME one of "
                             f"{', '.join((*_MATERIAL_OPTIONS, *_SETTINGS_OPTIONS))}")
        kind = types[name]
        try:
            value = text if kind == "str" else int(text) if kind == "int" else float(text)
        except ValueError:
            raise InputError(f"--set {pair!r}: {text!r} is not "
                             f"{'an integer' if kind == 'int' else 'a number'}") from None
        (material if name in _MATERIAL_OPTIONS else settings)[name] = value
    return material, settings


def _main(argv=None) -> int:
    import argparse
    from dataclasses import replace

    from wam.errors import WamError

    from .materials import MPM_PRESETS, mpm_material

    ap = argparse.ArgumentParser(prog="python -m wam.datagen.mpm.calibrate",
                                 description="settled repose angle of slumped cones (docs/mpm.md)")
    ap.add_argument("frictions", nargs="*", type=float, help="Newton frictions to measure (the table)")
    ap.add_argument("--material", default="dry_sand", choices=sorted(MPM_PRESETS),
                    help="preset whose density and cohesion the table uses")
    ap.add_argument("--presets", action="store_true",
                    help="measure every preset as used at --spacing (its friction at that spacing) instead")
    ap.add_argument("--spacing", type=float, default=COARSE.spacing_m, help="particle spacing [m]")
    ap.add_argument("--flank", type=float, default=45.0, help="flank angle the cone is built with [deg]")
    ap.add_argument("--settle-s", type=float, default=8.0, help="longest simulated slump [s]")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="change a material or solver option, e.g. viscosity_pa_s=1e4, "
                         "integration_scheme=gimp, critical_fraction=0.5 (repeatable)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        material_changes, settings_changes = _options(args.set)
    except WamError as err:
        ap.exit(2, f"wam: {err}\n")
    settings = COARSE.with_(spacing_m=args.spacing, **settings_changes)
    if args.presets:
        runs = [replace(mpm_material(name, spacing_m=args.spacing), **material_changes)
                for name in MPM_PRESETS]
    else:
        base = replace(MPM_PRESETS[args.material], **material_changes)
        runs = [replace(base, friction=float(mu)) for mu in args.frictions] or [base]
    for mat in runs:
        m = measure_repose_angle(mat, settings=settings, flank_deg=args.flank, settle_s=args.settle_s,
                                 device=args.device, seed=args.seed)
        rest = f"at rest after {m.settle_time_s:.1f} s" if m.at_rest else \
            f"NOT at rest after {m.settle_time_s:.1f} s (fastest {m.max_speed_m_s:.3f} m/s)"
        print(f"{mat.name}: friction {m.friction:.3f}  cohesion {mat.cohesion_pa:.0f} Pa  "
              f"built at {m.start_flank_deg:.0f} deg, angle {m.angle_deg:5.1f} deg "
              f"(preset {mat.repose_angle_deg:.0f})  peak {m.peak_height_m:.2f} m  {rest}  "
              f"({m.particles} particles)", flush=True)
    return 0


if __name__ == "__main__":  # python -m wam.datagen.mpm.calibrate [--material NAME] MU... | --presets
    raise SystemExit(_main())
