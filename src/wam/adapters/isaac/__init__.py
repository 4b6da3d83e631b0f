"""Isaac Sim particle stages (USD) -> samples: ``wam convert isaac``; and the writer of such stages.

Importing this package does not import ``pxr``; reading and writing do, on use. See docs/dem.md.
"""

from __future__ import annotations

from .write import BUCKET_PRIM, PARTICLES_PRIM, write_episode_stage

__all__ = ["BUCKET_PRIM", "PARTICLES_PRIM", "write_episode_stage"]
