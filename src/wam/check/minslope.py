"""MinSlope's physical checks: conservation, repose, step collapse, symmetry, grid convergence,
anisotropy, label closure and fill factors (see :mod:`wam.check.physics`).

The relaxation scenes are synthetic and built at any spacing; the scoop rows run real episodes of
:class:`wam.datagen.minslope.MinSlopeEnv`.
"""

from __future__ import annotations

import math

import numpy as np

from wam.check.physics import CheckRow, register
from wam.datagen.minslope.materials import MATERIALS
from wam.datagen.minslope.relax import STOP_MARGIN_RAD, relax, relax_all

__all__ = [
    "cone_slopes_deg",
    "face_cut_delta_h",
    "grid_convergence",
    "step_collapse",
]

DOMAIN = "minslope"


def _row(check, case, measured, expected, passed, value=None):
    return CheckRow(
        check, DOMAIN, case, measured, expected, bool(passed), None if value is None else float(value)
    )


# ---- scenes ------------------------------------------------------------------------------------


def step_collapse(
    resolution_m: float,
    repose_angle_rad: float,
    *,
    height_m: float = 3.0,
    step_x_m: float = 4.0,
    length_m: float = 12.0,
    width_m: float = 2.4,
) -> dict:
    """Collapse a vertical step (uniform in y) and measure it.

    Returns the relaxed heights ``z`` and the measured slope [deg] and toe advance [m] (the slope line
    fitted between 20 % and 80 % of the height, intersected with the ground), beside the analytic
    advance ``H / (2 tan theta)`` of a theta slope holding the step's volume.
    """
    nx, ny = round(length_m / resolution_m), round(width_m / resolution_m)
    x = (np.arange(nx) + 0.5) * resolution_m
    z = np.zeros((nx, ny))
    z[x < step_x_m, :] = height_m
    volume = z.sum()
    relax_all(z, resolution_m=resolution_m, repose_angle_rad=repose_angle_rad)
    profile = z[:, ny // 2]
    band = (profile > 0.2 * height_m) & (profile < 0.8 * height_m)
    b, a = np.polyfit(x[band], profile[band], 1)
    return {
        "z": z,
        "mass_error": abs(z.sum() - volume) / volume,
        "slope_deg": math.degrees(math.atan(-b)),
        "advance_m": -a / b - step_x_m,
        "analytic_advance_m": height_m / (2.0 * math.tan(repose_angle_rad)),
    }


def face_cut_delta_h(
    resolution_m: float,
    *,
    repose_angle_rad: float = math.radians(34.0),
    length_m: float = 12.0,
    width_m: float = 6.0,
    toe_x_m: float = 8.0,
    height_m: float = 3.0,
) -> tuple[np.ndarray, float]:
    """delta_h [m] of one slot cut into the foot of a pile face and relaxed, and the cut volume [m^3].

    The face stands like a built pile (:mod:`wam.datagen.minslope.piles`, a degree below theta) and
    faces +x; the slot (2 m wide, 2 m into the face, down to 0.2 m above the ground) is the same world
    rectangle at every spacing that divides 0.2 m.
    """
    nx, ny = round(length_m / resolution_m), round(width_m / resolution_m)
    x = (np.arange(nx) + 0.5) * resolution_m
    y = (np.arange(ny) + 0.5) * resolution_m
    xx, yy = np.meshgrid(x, y, indexing="ij")
    z0 = np.clip(math.tan(repose_angle_rad - STOP_MARGIN_RAD) * (toe_x_m - xx), 0.0, height_m)
    slot = (xx > toe_x_m - 2.0) & (xx < toe_x_m + 0.4) & (np.abs(yy - 0.5 * width_m) < 1.0)
    z = z0.copy()
    z[slot] = np.minimum(z[slot], 0.2)
    cut = float((z0 - z).sum()) * resolution_m**2
    grow = slot.copy()
    grow[1:] |= slot[:-1]
    grow[:-1] |= slot[1:]
    grow[:, 1:] |= slot[:, :-1]
    grow[:, :-1] |= slot[:, 1:]
    relax(z, np.flatnonzero(grow), resolution_m=resolution_m, repose_angle_rad=repose_angle_rad)
    return z - z0, cut


def _block_mean(a: np.ndarray, f: int) -> np.ndarray:
    return a.reshape(a.shape[0] // f, f, a.shape[1] // f, f).mean(axis=(1, 3))


def grid_convergence(spacings_m: tuple[float, ...], **scene) -> dict[float, float]:
    """L1 of delta_h (block means on the coarsest grid) against the finest spacing, over the cut volume."""
    coarse = max(spacings_m)
    fine = min(spacings_m)
    maps = {}
    cut = None
    for res in spacings_m:
        dh, v = face_cut_delta_h(res, **scene)
        maps[res] = _block_mean(dh, round(coarse / res))
        cut = v if res == fine else cut
    ref = maps[fine]
    return {res: float(np.abs(m - ref).sum()) * coarse**2 / cut for res, m in maps.items() if res != fine}


def cone_slopes_deg(
    repose_angle_rad: float, *, resolution_m: float = 0.2, azimuths_deg=(0.0, 22.5, 45.0)
) -> dict:
    """Slope [deg] of a relaxed cone along rays at ``azimuths_deg`` (the 8-neighbour anisotropy)."""
    from scipy import ndimage

    n = 81
    c = (n - 1) / 2
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    r = np.hypot(ii - c, jj - c) * resolution_m
    peak = 3.0
    z = np.clip(peak - r * math.tan(math.radians(60.0)), 0.0, None)  # far too steep, relaxes outwards
    relax_all(z, resolution_m=resolution_m, repose_angle_rad=repose_angle_rad)
    top = z.max()
    out = {}
    for az in azimuths_deg:
        s = np.linspace(0.0, c * 0.95, 400)
        pi = c + s * math.cos(math.radians(az))
        pj = c + s * math.sin(math.radians(az))
        h = ndimage.map_coordinates(z, [pi, pj], order=1)
        band = (h > 0.25 * top) & (h < 0.75 * top)
        b = np.polyfit(s[band] * resolution_m, h[band], 1)[0]
        out[az] = math.degrees(math.atan(-b))
    return out


# ---- rows --------------------------------------------------------------------------------------


@register(DOMAIN)
def repose_and_step_collapse(size: str) -> list[CheckRow]:
    """Repose angle at rest per material, and the toe advance of a step collapse against the analytic one."""
    rows = []
    for m in MATERIALS.values():
        r = step_collapse(0.2, m.repose_angle_rad)
        err = r["slope_deg"] - m.repose_angle_deg
        rows.append(
            _row(
                "repose angle at rest (step collapse)",
                f"{m.name}, 0.2 m",
                f"{r['slope_deg']:.2f} deg",
                f"{m.repose_angle_deg:.1f} deg +- 0.1",
                abs(err) <= 0.1,
                r["slope_deg"],
            )
        )
    theta = MATERIALS["dry_sand"].repose_angle_rad
    for res in (0.2, 0.1, 0.05) if size == "full" else (0.2,):
        r = step_collapse(res, theta)
        rel = r["advance_m"] / r["analytic_advance_m"] - 1.0
        rows.append(
            _row(
                "step-collapse slope",
                f"dry_sand, {res} m, H 3 m",
                f"{r['slope_deg']:.2f} deg",
                "34.0 deg +- 0.1 at every spacing",
                abs(r["slope_deg"] - 34.0) <= 0.1,
                r["slope_deg"],
            )
        )
        rows.append(
            _row(
                "step-collapse toe advance",
                f"dry_sand, {res} m, H 3 m",
                f"{r['advance_m']:.3f} m ({100 * rel:+.2f} %)",
                f"{r['analytic_advance_m']:.3f} m +- 0.4 %",
                abs(rel) <= 0.004,
                rel,
            )
        )
        rows.append(
            _row(
                "mass conservation (relaxation)",
                f"step collapse, {res} m",
                f"{r['mass_error']:.1e} rel",
                "<= 1e-12 rel",
                r["mass_error"] <= 1e-12,
                r["mass_error"],
            )
        )
    return rows


@register(DOMAIN)
def symmetry(size: str) -> list[CheckRow]:
    """Mirror and quarter-turn symmetric problems give symmetric answers; a y-uniform one stays level."""
    theta = MATERIALS["dry_sand"].repose_angle_rad
    r = step_collapse(0.2, theta)
    z = r["z"]
    y = np.arange(z.shape[1]) * 0.2
    tilt = float(np.max(np.abs(np.polyfit(y, z.T, 1)[0]))) * (y[-1] - y[0] + 0.2)
    rows = [
        _row(
            "symmetry: y-uniform step stays level",
            "12 x 2.4 m, 0.2 m",
            f"{tilt:.1e} m tilt over 2.4 m",
            "<= 1e-6 m",
            tilt <= 1e-6,
            tilt,
        )
    ]
    # A slot cut into the middle of the step: symmetric under y -> -y.
    nx, ny = 60, 12
    z = np.zeros((nx, ny))
    z[:20] = 3.0
    z[15:20, 4:8] = 0.5
    relax_all(z, resolution_m=0.2, repose_angle_rad=theta)
    mirror = float(np.abs(z - z[:, ::-1]).max())
    rows.append(
        _row(
            "symmetry: mirror",
            "slot in a step, 0.2 m",
            f"{mirror:.1e} m",
            "<= 1e-9 m",
            mirror <= 1e-9,
            mirror,
        )
    )
    # A square pit in a square plateau: symmetric under a quarter turn.
    n = 40
    z = np.zeros((n, n))
    z[8:32, 8:32] = 2.0
    z[16:24, 16:24] = 0.0
    relax_all(z, resolution_m=0.2, repose_angle_rad=theta)
    turn = float(np.abs(z - np.rot90(z)).max())
    rows.append(
        _row(
            "symmetry: quarter turn",
            "pit in a plateau, 0.2 m",
            f"{turn:.1e} m",
            "<= 1e-9 m",
            turn <= 1e-9,
            turn,
        )
    )
    return rows


@register(DOMAIN)
def anisotropy(size: str) -> list[CheckRow]:
    """Slope of a relaxed cone by azimuth: the 8-neighbour talus is exact on axes and diagonals only."""
    rows = []
    names = ("dry_sand", "gravel") if size == "full" else ("dry_sand",)
    for name in names:
        m = MATERIALS[name]
        s = cone_slopes_deg(m.repose_angle_rad)
        spread = max(s.values()) - min(s.values())
        text = ", ".join(f"{v:.1f} at {k:g}" for k, v in s.items())
        bound = math.degrees(math.atan(math.tan(m.repose_angle_rad) / math.cos(math.radians(22.5))))
        # Stable planes: theta on the axes and diagonals, up to ``bound`` between them; the relaxed
        # cone is convex, so along the diagonal the fit reads a little below theta.
        rows.append(
            _row(
                "anisotropy: cone slope by azimuth",
                f"{name}, 0.2 m",
                f"{text} deg",
                f"{m.repose_angle_deg:.0f} to {bound:.1f} deg, spread <= 2.5",
                spread <= 2.5,
                spread,
            )
        )
    return rows


@register(DOMAIN)
def convergence(size: str) -> list[CheckRow]:
    """delta_h of one slot cut converges as the grid refines (L1 against the finest grid over V)."""
    spacings = (0.2, 0.1, 0.05) if size == "full" else (0.2, 0.1)
    scene = {} if size == "full" else {"length_m": 10.0, "width_m": 4.0, "toe_x_m": 7.0, "height_m": 2.0}
    errors = grid_convergence(spacings, **scene)
    rows = []
    for res, err in sorted(errors.items(), reverse=True):
        rows.append(
            _row(
                "grid convergence: L1 of delta_h / V",
                f"{res} m vs {min(spacings)} m, slot in a face",
                f"{100 * err:.2f} %",
                "<= 2 %",
                err <= 0.02,
                err,
            )
        )
    return rows


def _episode_scoops(names, scoops, seed=0):
    """(material, result, env) of heuristic scoops, every other one long and deep, on training piles."""
    from wam.datagen.minslope.env import MinSlopeEnv
    from wam.datagen.minslope.piles import geometries

    out = []
    for k, name in enumerate(names):
        env = MinSlopeEnv(geometries("train")[k % 6], MATERIALS[name], seed=seed + k)
        rng = np.random.default_rng([seed, k])
        for s in range(scoops):
            a = env.heuristic_action(rng)
            if s % 2 == 0:
                a[3:5] = rng.uniform(0.6, 1.0, size=2)
            out.append((name, env.step(a), env))
            if env.done:
                break
    return out


@register(DOMAIN)
def scoops(size: str) -> list[CheckRow]:
    """Per-scoop mass conservation, label closure and the fill-factor distribution on real episodes."""
    from wam.adapters.minslope import scoop_sample

    names = list(MATERIALS) if size == "full" else ["dry_sand", "gravel"]
    results = _episode_scoops(names, 24 if size == "full" else 8)
    rows = []
    err = max(
        abs(float(r.pre.z.sum() - r.post.z.sum()) * 0.04 - r.volume_m3) / env.initial_volume_m3
        for _, r, env in results
    )
    rows.append(
        _row(
            "mass conservation per scoop",
            f"{len(results)} scoops, {len(names)} materials",
            f"{err:.1e} of the pile",
            "<= 1e-12",
            err <= 1e-12,
            err,
        )
    )
    # The Global-60 map is the whole workspace, so its drop must be the loaded volume (to the float32
    # rounding of the stored heights); a local ROI sees only the part of the change under it (a
    # slide can run up the face beyond it).
    for roi, tolerance in (("global60", 1e-4), ("roi10", 0.05)):
        closure = []
        for _, r, _ in results:
            if r.volume_m3 < 0.5:
                continue
            sample = scoop_sample(r, episode=0, step=0, spec=roi)
            drop = -float(np.nansum(sample["delta_h"])) * 0.04
            closure.append(drop / r.volume_m3)
        closure = np.array(closure)
        worst = float(np.max(np.abs(closure - 1.0)))
        rows.append(
            _row(
                "label closure: map drop / loaded volume",
                f"{roi}, {len(closure)} scoops >= 0.5 m^3",
                f"median {np.median(closure):.4f}, {closure.min():.4f}-{closure.max():.4f}",
                f"1 +- {tolerance:g}",
                worst <= tolerance,
                worst,
            )
        )
    # Fill factor of the scoops whose cut met at least 1.1 heaped capacities: the bucket could fill.
    for name in names:
        m = MATERIALS[name]
        f = np.array([r.volume_m3 / r.plan.capacity_m3 for n, r, _ in results
                      if n == name and r.plan.swept_volume_m3 >= 1.1 * r.plan.capacity_m3])
        if not len(f):
            continue
        lo, hi = m.fill_factor_range
        rows.append(
            _row(
                "fill factor of scoops cutting >= 1.1 C",
                f"{name}, {len(f)} scoops",
                f"median {np.median(f):.3f}, {f.min():.3f}-{f.max():.3f}",
                f"max <= {hi:.2f}, median >= {lo - 0.15:.2f} (handbook {lo:.2f}-{hi:.2f})",
                f.max() <= hi + 1e-9 and np.median(f) >= lo - 0.15,
                float(np.median(f)),
            )
        )
    return rows
