"""``wam bench dem``: spheres, particle-steps/s and scoops/s of the Warp DEM on a device."""

from __future__ import annotations

import argparse
import time

from wam.cli import options

COMMAND = ("bench", "dem")
HELP = "time Warp DEM scoops (spheres, particle-steps/s, scoops/s) on this device"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    options.add_device(parser)
    parser.add_argument("--radius", type=options.positive, default=None,
                        help="mean sphere radius [m] (default 0.25 on cpu, 0.1 on cuda)")
    parser.add_argument("--envs", type=options.count(1), default=1, help="piles simulated together")
    parser.add_argument("--section", type=options.positive, default=12.0,
                        help="side of each pile section [m]")
    parser.add_argument("--settle", type=options.positive, default=3.0,
                        help="longest settle after the scoop [s]")
    options.add_seed(parser)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from wam.cli.generate_dem import resolve_device
    from wam.datagen.dem.materials import dem_material
    from wam.datagen.dem.scene import DemScene
    from wam.datagen.dem.scoop import run_scoops, surface
    from wam.datagen.particle_piles import choose_action, episode_specs, pile_section, trim_approach
    from wam.geometry.bucket import DEFAULT_BUCKET

    device = resolve_device(args.device)
    radius = args.radius if args.radius is not None else (0.1 if device.startswith("cuda") else 0.25)
    specs = episode_specs(args.envs, seed=args.seed)
    sections = [pile_section(s, section_m=args.section) for s in specs]
    grids = [g for g, _ in sections]
    scene = DemScene(grids, material=[dem_material(s.material) for s in specs], radius_m=radius,
                     bucket=DEFAULT_BUCKET, device=device, seed=args.seed)
    scene.step(2)  # warm-up: kernel load or compilation, first grid build (not timed)
    import warp as wp

    wp.synchronize_device(device)
    t0 = time.perf_counter()
    n = 50
    scene.step(n)
    wp.synchronize_device(device)
    step_rate = n / (time.perf_counter() - t0)
    rng = np.random.default_rng(args.seed)
    trajs = [trim_approach(choose_action(surface(scene, e, grids[e]), sections[e][1], rng,
                                         bucket=DEFAULT_BUCKET)[1].trajectory) for e in range(args.envs)]
    steps0 = scene.steps
    t0 = time.perf_counter()
    out = run_scoops(scene, trajs, grids, settle_s=args.settle)
    wall = time.perf_counter() - t0
    psteps = (scene.steps - steps0) * scene.particle_count
    print(f"device {device} (warp {wp.config.version}), radius {radius} m, dt {scene.dt_s * 1e3:.3f} ms, "
          f"{scene.particle_count} spheres ({args.envs} piles: "
          + ", ".join(str(e.count) for e in scene.envs) + ")")
    print(f"{step_rate:.1f} steps/s = {step_rate * scene.particle_count:.3g} particle-steps/s "
          f"(free stepping); scoop batch: {scene.steps - steps0} steps ({out[0].sim_time_s:.1f} s "
          f"simulated, settling included) in {wall:.1f} s = {psteps / wall:.3g} particle-steps/s, "
          f"{args.envs / wall:.3f} scoops/s; loaded "
          + ", ".join(f"{o.loaded_volume_m3:.2f}" for o in out) + " m^3")
    return 0
