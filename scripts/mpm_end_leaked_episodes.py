"""Copy a Newton MPM store, ending each episode before its first scoop whose particles leaked.

Stores written before `wam generate mpm` checked for particles that fall through the ground plane
(2026-12-14: one scoop of 520 on an H100, four cells ending 26-965 m below the ground) hold such
samples; the generator now ends the episode itself (docs/mpm.md, "Particles through the ground").
This applies the same rule to the maps: a scoop leaked when a valid cell's post-scoop surface
(height + delta_h) lies more than one particle spacing below the ground at z = 0. That scoop and
the rest of its episode are dropped; splits, contexts and provenance are kept, and the norm is
recomputed from the remaining train split.

    python scripts/mpm_end_leaked_episodes.py IN.zarr OUT.zarr
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from wam.schemas.sample import ARRAYS
from wam.schemas.store import SampleStore, StoreWriter


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source")
    parser.add_argument("out")
    args = parser.parse_args(argv)
    src = SampleStore.open(args.source)
    spacing_m = float(src.provenance["config"]["settings"]["spacing_m"])
    attrs = src.attrs
    table = src.episodes_table()
    fields = list(attrs.get("context_fields", {}))
    provenance = {**src.provenance, "repair": {"script": "scripts/mpm_end_leaked_episodes.py",
                                               "source": args.source, "below_ground_m": spacing_m}}
    writer = StoreWriter(args.out, domain=src.domain, roi_cells=src.roi_cells, resolution_m=src.resolution_m,
                         roi_size_m=src.roi_size_m, bucket_capacity_m3=src.bucket_capacity_m3,
                         tau_h_m=src.tau_h_m, provenance=provenance, chunk_samples=src.chunk_samples)
    dropped = []
    with writer:
        for i, eid in enumerate(table["id"].tolist()):
            first, n = int(table["first_sample"][i]), int(table["n_samples"][i])
            rows = {name: src.read(name, slice(first, first + n)) for name in ARRAYS if name != "split"}
            post = np.where(rows["valid"].astype(bool), rows["height"] + rows["delta_h"], 0.0)
            leaked = np.flatnonzero((post < -spacing_m).any(axis=(1, 2)))
            keep = int(leaked[0]) if leaked.size else n
            if keep < n:
                dropped.append({"episode": eid, "kept": keep, "dropped": n - keep,
                                "lowest_post_m": float(post[keep].min())})
            if keep == 0:
                continue
            context = {k: (table[k][i].item() if hasattr(table[k][i], "item") else str(table[k][i]))
                       for k in fields}
            writer.append_episode(eid, {k: v[:keep] for k, v in rows.items()}, context=context,
                                  split=int(table["split"][i]))
    print(json.dumps({"source": args.source, "out": args.out, "episodes_cut": dropped}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
