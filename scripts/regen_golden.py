"""Regenerate the golden outputs in tests/golden/ (fields, metric cache, EPDMS of one scene).

    .venv/bin/python scripts/regen_golden.py

Run it after bumping FIELDS_VERSION, METRIC_CACHE_VERSION or SCORER_VERSION for a deliberate
change of what they guard, and commit the new files with the bump; tests/golden/test_golden.py
then passes again. Never run it to silence a changed output without a version bump.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.golden.scene import (  # noqa: E402
    EPDMS_FILE,
    FIELDS_FILE,
    METRIC_CACHE_FILE,
    VERSIONS,
    VERSIONS_FILE,
    compute_all,
)


def main() -> None:
    out = compute_all()
    np.savez_compressed(FIELDS_FILE, **out["fields"])
    np.savez_compressed(METRIC_CACHE_FILE, **out["metric_cache"])
    EPDMS_FILE.write_text(json.dumps(out["epdms"], indent=1, sort_keys=True) + "\n")
    versions = {name: version for name, (version, _) in VERSIONS.items()}
    VERSIONS_FILE.write_text(json.dumps(versions, indent=1, sort_keys=True) + "\n")
    for path in (FIELDS_FILE, METRIC_CACHE_FILE, EPDMS_FILE, VERSIONS_FILE):
        print(f"wrote {path} ({path.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
