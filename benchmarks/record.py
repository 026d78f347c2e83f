"""The ``--out FILE`` record the benchmark scripts share: their figures as JSON beside a machine
line (CPU model, cores, load average at start and end, date, library versions), so a documented
speed figure has a stored output behind it and says what machine and load it was measured under.

    rec = Recorder(args.out)        # at the start: takes the load average and the date
    ...
    rec.write({"rows": [...]})      # at the end: writes {"script", "argv", "machine", "figures"}

``Recorder(None)`` writes nothing, so a script without ``--out`` behaves as before.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
import sys
from importlib import metadata
from pathlib import Path

#: libraries whose versions the machine line records, by the distributions that provide them
#: (Open3D's CPU wheel is ``open3d-cpu``); absent ones are recorded as null
VERSIONED = {"torch": ("torch",), "open3d": ("open3d", "open3d-cpu"), "numpy": ("numpy",),
             "trimesh": ("trimesh",), "onnxruntime": ("onnxruntime",), "numba": ("numba",)}


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, or platform.processor() where there is none."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _version(dists: tuple[str, ...]) -> str | None:
    for dist in dists:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return None


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


class Recorder:
    """Collects the machine line at construction and writes the figures with it to ``path``."""

    def __init__(self, path: Path | str | None):
        self.path = Path(path) if path is not None else None
        self.started = dt.datetime.now(dt.timezone.utc)
        self.load_start = _load()

    def machine(self) -> dict:
        """CPU, cores, load average (1, 5, 15 min) at start and now, UTC date, Python and library versions."""
        return {"cpu_model": cpu_model(), "cores": os.cpu_count(), "load_start": self.load_start,
                "load_end": _load(), "date": self.started.strftime("%Y-%m-%dT%H:%M:%SZ"),
                "seconds": round((dt.datetime.now(dt.timezone.utc) - self.started).total_seconds(), 1),
                "python": platform.python_version(), "versions": {lib: _version(d) for lib, d in VERSIONED.items()},
                "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}

    def write(self, figures: dict) -> None:
        """Write ``{"script", "argv", "machine", "figures"}`` to the path (nothing when there is none)."""
        if self.path is None:
            return
        payload = {"script": Path(sys.argv[0]).name, "argv": sys.argv[1:], "machine": self.machine(),
                   "figures": figures}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(payload, indent=1, sort_keys=True, allow_nan=False) + "\n")
        tmp.replace(self.path)
        print(f"wrote {self.path}", file=sys.stderr)
