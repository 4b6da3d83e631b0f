"""Warp start-up for the Warp-based domains (MPM, DEM): a known kernel cache, and a note when kernels compile.

Warp compiles every kernel on first use (several minutes on a 2-core CPU for the implicit MPM
solver) and caches the binaries. The cache lives in ``$WARP_CACHE_PATH`` when set, else in
``~/.cache/wam/warp``, so a second run starts in seconds.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["device_name", "init_warp", "versions", "warp_cache_path"]

_STARTED = False


def warp_cache_path() -> Path:
    """The folder Warp keeps compiled kernels in: ``$WARP_CACHE_PATH`` or ``~/.cache/wam/warp``."""
    return Path(os.environ.get("WARP_CACHE_PATH") or Path.home() / ".cache" / "wam" / "warp")


def init_warp(*, quiet: bool = True) -> None:
    """Initialise Warp once with the known cache folder, and say that compilation may happen.

    Must run before the first ``import warp`` elsewhere sets another cache; safe to call again.
    """
    global _STARTED
    if _STARTED:
        return
    path = warp_cache_path()
    path.mkdir(parents=True, exist_ok=True)
    os.environ["WARP_CACHE_PATH"] = str(path)
    import warp as wp

    wp.config.kernel_cache_dir = str(path)
    wp.config.quiet = quiet
    wp.init()
    cached = any(path.rglob("*.o")) or any(path.rglob("*.so")) or any(path.rglob("*.cubin"))
    if not cached:
        print(
            f"wam: compiling Warp kernels into {path} (first run only; minutes on a small CPU)",
            file=sys.stderr,
            flush=True,
        )
    else:
        print(f"wam: Warp kernel cache {path} (kernels not yet cached compile now)", file=sys.stderr,
              flush=True)
    _STARTED = True


def device_name(device: str) -> str:
    """Resolve ``"cpu"``/``"cuda"``/``"cuda:N"`` to a Warp device alias, checking that it exists."""
    init_warp()
    import warp as wp

    from wam.errors import InputError

    try:
        return str(wp.get_device(device))
    except Exception as err:  # Warp raises RuntimeError/ValueError for unknown devices
        raise InputError(f"device {device!r}: not available to Warp ({err})") from err


def versions() -> dict[str, str]:
    """Versions of the simulator stack, for the provenance."""
    import newton
    import warp as wp

    return {"newton": str(newton.__version__), "warp": str(wp.config.version)}
