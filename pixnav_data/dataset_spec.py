"""Dataset specs: a whole dataset recipe (every split's episodes, scenes, seed and options) in
one versioned JSON file under ``manifests/datasets/``, run by ``pixnav-gen spec FILE``.

A spec says what ``pixnav-gen generate`` would be told, split by split::

    {"format": "pixnav-dataset-spec/1", "id": "learning-study", "notes": "...",
     "defaults": {"episodes_per_shard": 100},                 # applied to every split
     "splits": [{"split": "train", "episodes": 4500, "seed": 6,
                 "scenes": ["procedural:64:0", "aws_small_house_nodoors.glb"]},
                {"split": "val", "episodes": 450, "seed": 6, "scenes": ["procedural:16:100000"]}]}

Keys of a split (and of ``defaults``) are the long options of ``pixnav-gen generate`` with
``_`` for ``-``. Scene files, folders, globs and the ROOT of ``hm3d:``/``mp3d:`` specs are
relative to the scenes root given on the command line (``--scenes-root``), so a spec names
scenes the way benchmark files do and runs wherever the scans are. Without ``--scenes-root``
files, folders and globs are found under the repository's ``scenes/`` (the real scenes it
ships); scan roots have no default.

``plan_version`` (``pixnav-gen generate --plan-version``) fixes how the episodes are dealt to the
scenes, so a spec makes the same bytes after the generator's default changes: a spec without it
gets the current plan (2, every scene used); the shipped specs pin 1, the plan their datasets
were made with.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from pixnav_core.fileio import read_json
from pixnav_core.paths import shipped, shipped_or_path

from .errors import SpecError
from .sampler_stream import SAMPLER_STREAMS
from .sim.procgen.procedural import is_procedural
from .sim.scenes import DEFAULT_SCENES_ROOT

SPEC_FORMAT = "pixnav-dataset-spec/1"
#: a split's keys and their JSON types (bool is not an int here)
SPLIT_KEYS = {"split": str, "episodes": int, "seed": int, "scenes": list, "episodes_per_shard": int,
              "difficulties": list, "resolution": list, "hfov": float, "camera_height": float, "max_steps": int,
              "rgb_codec": str, "up": str, "allow_untextured": bool, "sampler_stream": str,
              "plan_version": int}
REQUIRED = ("split", "episodes", "scenes")
_AT_LEAST = {"episodes": 1, "seed": 0, "episodes_per_shard": 1, "max_steps": 1}
_PREFIXED = ("hm3d:", "mp3d:")


@dataclass
class DatasetSpec:
    """A loaded, checked spec: its splits with the defaults applied, in file order."""

    id: str
    path: Path
    splits: list[dict] = field(default_factory=list)
    notes: str = ""

    def needs_scenes_root(self) -> bool:
        """Whether any split names a scan root (``hm3d:``/``mp3d:``), which has no default root."""
        return any(str(s).startswith(_PREFIXED) for sp in self.splits for s in sp["scenes"])


def _check_value(path: Path, where: str, key: str, value: object) -> None:
    kind = SPLIT_KEYS.get(key)
    if kind is None:
        raise SpecError(path, f"{where}.{key}: unknown key; known: {', '.join(SPLIT_KEYS)}")
    ok = isinstance(value, kind) and not (kind is int and isinstance(value, bool))
    if kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok:
        raise SpecError(path, f"{where}.{key}: expected {kind.__name__}, got {json.dumps(value)}")
    if key in _AT_LEAST and value < _AT_LEAST[key]:
        raise SpecError(path, f"{where}.{key}: must be >= {_AT_LEAST[key]}, got {value}")
    if kind is list and (not value or not all(isinstance(v, (str, int)) and not isinstance(v, bool) for v in value)):
        raise SpecError(path, f"{where}.{key}: expected a non-empty list of strings or integers")
    if key == "sampler_stream" and value not in SAMPLER_STREAMS:
        raise SpecError(path, f"{where}.{key}: expected {' or '.join(SAMPLER_STREAMS)}, got {json.dumps(value)}")
    if key == "resolution" and (len(value) != 2 or not all(isinstance(v, int) and v > 0 for v in value)):
        raise SpecError(path, f"{where}.{key}: expected [height, width] in pixels, got {json.dumps(value)}")


def spec_path(name: str | Path) -> Path:
    """A spec's path: ``name`` itself when it is a file, else the shipped spec of that id
    (``learning-study`` is ``manifests/datasets/learning-study.json`` wherever the toolkit is)."""
    path, is_id = shipped_or_path(name, "datasets")
    if is_id and not path.is_file():
        raise SpecError(name, f"no such file nor shipped dataset spec; shipped: {', '.join(shipped('datasets'))}")
    return path


def load_dataset_spec(path: str | Path) -> DatasetSpec:
    """Read and check a spec file (a path or a shipped id); SpecError naming the file and field."""
    path = spec_path(path)
    doc = read_json(path, SpecError, what="dataset spec")
    if not isinstance(doc, dict) or doc.get("format") != SPEC_FORMAT:
        raise SpecError(path, f"not a dataset spec (format must be {SPEC_FORMAT!r})")
    extra = set(doc) - {"format", "id", "notes", "defaults", "splits"}
    if extra:
        raise SpecError(path, f"unknown top-level key(s) {', '.join(sorted(extra))}")
    if not isinstance(doc.get("id"), str) or not doc["id"]:
        raise SpecError(path, "id: expected a non-empty string")
    defaults = doc.get("defaults", {})
    if not isinstance(defaults, dict):
        raise SpecError(path, "defaults: expected an object")
    for key, value in defaults.items():
        if key in ("split", "episodes"):
            raise SpecError(path, f"defaults.{key}: set per split, not as a default")
        _check_value(path, "defaults", key, value)
    splits = doc.get("splits")
    if not isinstance(splits, list) or not splits:
        raise SpecError(path, "splits: expected a non-empty list")
    out, names = [], set()
    for i, sp in enumerate(splits):
        where = f"splits[{i}]"
        if not isinstance(sp, dict):
            raise SpecError(path, f"{where}: expected an object")
        merged = {**defaults, **sp}
        for key, value in sp.items():
            _check_value(path, where, key, value)
        for key in REQUIRED:
            if key not in merged:
                raise SpecError(path, f"{where}.{key}: missing")
        if merged["split"] in names:
            raise SpecError(path, f"{where}.split: {merged['split']!r} appears twice")
        names.add(merged["split"])
        out.append(merged)
    return DatasetSpec(id=doc["id"], path=path, splits=out, notes=str(doc.get("notes", "")))


def _scene_arg(spec: str, root: Path | None) -> str:
    """A spec's scene entry as a --scenes value: files and scan roots joined to the scenes root."""
    if is_procedural(spec):
        return spec
    for prefix in _PREFIXED:
        if spec.startswith(prefix):
            rest = spec[len(prefix):]
            scan_root, sep, tail = rest.partition(":")
            return prefix + str(_under(root, scan_root)) + sep + tail
    return str(_under(root, spec))


def _under(root: Path | None, rel: str) -> Path:
    p = Path(rel)
    return p if p.is_absolute() or root is None else root / p


def generate_argv(split: dict, scenes_root: str | Path | None) -> list[str]:
    """The ``pixnav-gen generate`` options of one checked split (without --out and run options);
    scene files are joined to ``scenes_root``, or to the repository's ``scenes/`` when it is None."""
    root = Path(scenes_root) if scenes_root is not None else DEFAULT_SCENES_ROOT
    argv: list[str] = []
    for key, value in split.items():
        opt = "--" + key.replace("_", "-")
        if key == "scenes":
            for s in value:
                argv += ["--scenes", _scene_arg(str(s), root)]
        elif key == "difficulties":
            argv += [opt, ",".join(map(str, value))]
        elif key == "resolution":
            argv += [opt, f"{value[0]}x{value[1]}"]
        elif key == "allow_untextured":
            argv += [opt] if value else []
        else:
            argv += [opt, str(value)]
    return argv
