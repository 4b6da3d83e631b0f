"""``wam bench chrono-style``: CPU seconds per scoop of the pybullet sphere domain, frames written."""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("bench", "chrono-style")
HELP = "time pybullet sphere scoops written as Chrono files (CPU seconds per scoop, spheres, steps)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--format", default="gpu-csv", choices=("gpu-csv", "gpu-hdf5", "deme-csv"),
                        help="Chrono output format written (as `generate chrono-style`)")
    parser.add_argument("--scoops", type=options.count(1), default=2, help="scoops of the one episode")
    parser.add_argument("--episode", type=options.count(0), default=0,
                        help="which episode of the plan (its pile and material)")
    parser.add_argument("--radius", type=options.positive, default=None,
                        help="mean sphere radius [m] (default 0.18)")
    parser.add_argument("--section", type=options.positive, default=None,
                        help="side of the simulated section [m] (default 10)")
    parser.add_argument("--every-sphere", action="store_true",
                        help="simulate the whole bed in every scoop (no held region away from the bucket)")
    options.add_seed(parser)


def run(args: argparse.Namespace) -> int:
    import tempfile
    import time
    from dataclasses import replace
    from pathlib import Path

    from wam.datagen.particle_piles import episode_specs
    from wam.datagen.pybullet.episode import SimConfig, simulate_episode
    from wam.geometry.bucket import DEFAULT_BUCKET

    config = SimConfig(spread=0.1 if args.format == "deme-csv" else 0.0)
    given = (("radius_m", args.radius), ("section_m", args.section))
    config = replace(config, **{k: v for k, v in given if v is not None})
    if args.every_sphere:
        config = replace(config, active_margin_m=None)
    spec = episode_specs(args.episode + 1, seed=args.seed)[args.episode]
    with tempfile.TemporaryDirectory(prefix="wam-bench-chrono-") as tmp:
        cpu0, wall0 = time.process_time(), time.perf_counter()
        meta = simulate_episode(spec, scoops=args.scoops, config=config, folders={args.format: Path(tmp)},
                                bucket=DEFAULT_BUCKET)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    sim = meta["simulator"]
    steps = round(sim["simulated_time_s"] / config.dt_s)
    print(f"pybullet, {spec.material.name}, radius {config.radius_m} m, section {config.section_m} m, "
          f"{sim['spheres']} spheres, simulated per scoop: "
          + ("all" if args.every_sphere else ", ".join(map(str, sim["simulated_spheres"]))))
    print(f"{args.scoops} scoops, {steps} steps, {sim['frames']} frames ({args.format}) in {cpu:.1f} CPU-s "
          f"({wall:.1f} s wall): {cpu / args.scoops:.1f} CPU-s per scoop, episode set-up included; "
          "loaded " + ", ".join(f"{v:.2f}" for v in sim["loaded_m3"]) + " m^3")
    return 0
