"""``wam bench mpm``: particles, steps/s and seconds per scoop of Newton's implicit MPM on a device."""

from __future__ import annotations

import argparse
import time

from wam.cli import options

COMMAND = ("bench", "mpm")
HELP = "time Newton implicit-MPM scoops (particles, steps/s, s/scoop) on this device"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from wam.cli.generate_mpm import add_solver_arguments

    add_solver_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from wam.cli.generate_mpm import solver_settings
    from wam.datagen.mpm.materials import mpm_material
    from wam.datagen.mpm.scene import MpmScene
    from wam.datagen.mpm.scoop import run_scoops, surface
    from wam.datagen.particle_piles import choose_action, episode_specs, pile_section, trim_approach
    from wam.datagen.warp_env import versions
    from wam.geometry.bucket import DEFAULT_BUCKET

    device = options.warp_device(args.device)
    settings = solver_settings(args, device)
    specs = episode_specs(args.envs, seed=args.seed)
    sections = [pile_section(s, section_m=args.section) for s in specs]
    materials = [mpm_material(s.material, spacing_m=settings.spacing_m) for s in specs]
    scene = MpmScene([g for g, _ in sections], material=materials,
                     settings=settings, bucket=DEFAULT_BUCKET, device=device, seed=args.seed, walls=True)
    # Warm-up (kernel compilation, first grid allocation) is not timed.
    scene.step(2)
    t0 = time.perf_counter()
    n = 10
    scene.step(n)
    steps_s = n / (time.perf_counter() - t0)
    grids = [g for g, _ in sections]
    rng = np.random.default_rng(args.seed)
    trajs = [trim_approach(choose_action(surface(scene, e, grids[e]), sections[e][1], rng,
                                         bucket=DEFAULT_BUCKET)[1].trajectory) for e in range(args.envs)]
    t0 = time.perf_counter()
    out = run_scoops(scene, trajs, grids)
    wall = time.perf_counter() - t0
    sim = out[0].sim_time_s
    print(f"device {device} ({versions()}), spacing {settings.spacing_m} m, "
          f"voxel {settings.voxel_size_m} m, "
          f"dt {settings.dt_s:.4f} s, {settings.max_iterations} iterations")
    print(f"particles {scene.particle_count} ({args.envs} piles), {steps_s:.2f} steps/s, "
          f"{wall:.1f} s per batch of {args.envs} scoops ({sim:.1f} s simulated each, settling included) "
          f"= {wall / args.envs:.2f} s/scoop, {args.envs / wall:.3f} scoops/s; loaded "
          + ", ".join(f"{o.loaded_volume_m3:.2f}" for o in out) + " m^3")
    return 0
