"""What every benchmark records about the machine it ran on, and how it writes its results."""

from __future__ import annotations

import json
import os
import platform
from importlib.metadata import version
from pathlib import Path

import numpy as np


def environment() -> dict:
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pydivsufsort": version("pydivsufsort"),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "load_average": os.getloadavg(),
    }


def write_json(path, payload) -> None:
    """Write a bench's results (bench/results/ is created on first use) and say where."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2))
    print(f"wrote {path}")
