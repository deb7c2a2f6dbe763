"""Machine and date stamp shared by every benchmark's JSON result."""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).parent / "results"


def machine_info(*packages: str) -> dict[str, Any]:
    """Where and when a benchmark ran, with the versions of the packages it measures."""
    versions: dict[str, str | None] = {}
    for name in ("numpy", "mujoco", "torch", *packages):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "packages": versions,
        "note": "2 shared cores: quote medians and ratios measured in one run",
    }


def write_result(name: str, result: dict[str, Any], *packages: str) -> Path:
    """Write `bench/results/<name>.json` with the machine stamp; returns the path."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    payload = {"benchmark": name, "machine": machine_info(*packages), **result}
    path.write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    return path
