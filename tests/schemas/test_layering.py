"""The store layer stands on its own: importing it loads no higher wam package."""

from __future__ import annotations

import json
import subprocess
import sys


def test_schemas_import_no_higher_layer():
    code = (
        "import json, sys\n"
        "import wam.schemas.store, wam.schemas.validate, wam.schemas.stats, wam.schemas.splits\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('wam.'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout)
    above = ("datasets", "datagen", "adapters", "train", "plan", "cli")
    higher = [m for m in loaded if m.split(".")[1] in above]
    assert higher == [], higher
