"""Chrono-style imports: folders of Chrono::GPU / DEM-Engine output frames to a sample store.

See docs/chrono.md for the file formats, the profile (``default_profile.yaml``) and the converter.
"""

from __future__ import annotations

from .convert import ChronoReport, convert_chrono, convert_run, run_folders, store_writer
from .formats import FORMATS
from .profile import ChronoProfile, default_profile_path, load_profile
from .run import ChronoRun, open_run

__all__ = [
    "FORMATS",
    "ChronoProfile",
    "ChronoReport",
    "ChronoRun",
    "convert_chrono",
    "convert_run",
    "default_profile_path",
    "load_profile",
    "open_run",
    "run_folders",
    "store_writer",
]
