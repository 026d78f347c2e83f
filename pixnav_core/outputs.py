"""Output paths checked before the work (issue 29): every command that writes calls
``check_output`` on each path it will write, before it loads a scene or a model, so an
output that cannot be written fails in a second with one line (``FileError``, exit 1) instead
of after the whole run. The check creates nothing: a failed command leaves no folder behind.

What it refuses, each as ``PATH: problem``:

- a path under a regular file (``a-file/sub``: no folder can be made there, even by root);
- a folder wanted where a file is, or a file wanted where a folder is;
- a missing parent folder, for writers that do not make one (``parents=False``);
- a folder that cannot be written in (permission, read-only file system): found by creating
  and removing an unnamed temporary file there, not by ``os.access``, which says yes to root;
- too little free space for what the command can already estimate (``need_bytes``).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .errors import FileError

#: test hook: when set, the free bytes every disk check sees (a small disk without filling one)
FREE_BYTES_ENV = "PIXNAV_FREE_BYTES"

#: bytes a recorded episode takes at least, per pixel of its frames (H x W): shards measured at
#: 120 x 160 hold 5.7-15.6 bytes per pixel per episode (109-300 KB an episode: study-v2's four train
#: scenes, PNG, and procedural apartments, PNG and JPEG); 4 stays below every one of them, so a run
#: refused on it could not have fitted (the calibrated projection checks the real need later)
EPISODE_BYTES_PER_PIXEL = 4


def free_bytes(path: str | os.PathLike) -> int:
    """Free bytes on the file system that holds ``path`` (or its nearest existing parent), or the
    value of the FREE_BYTES_ENV test hook."""
    if os.environ.get(FREE_BYTES_ENV):
        return int(os.environ[FREE_BYTES_ENV])
    p = Path(path).absolute()
    while not p.is_dir():
        p = p.parent
    return shutil.disk_usage(p).free


def episodes_floor_bytes(episodes: int, height: int, width: int) -> int:
    """The fewest bytes ``episodes`` recorded episodes of H x W frames take (EPISODE_BYTES_PER_PIXEL)."""
    return episodes * EPISODE_BYTES_PER_PIXEL * height * width


def human_bytes(n: float) -> str:
    """1234567 -> '1.2 MB' (decimal units)."""
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000.0
    return f"{n:.1f} TB"


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (``lexists``: a dangling link counts)."""
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _probe_write(folder: Path, path: Path) -> None:
    """FileError unless a file can be created in ``folder`` (an unnamed one where the file system
    allows it, else a named one removed at once)."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        where = "" if folder == path else f" in {folder}"
        raise FileError(path, f"cannot write{where}: {exc.strerror or exc}") from None


def check_output(path: str | os.PathLike, *, folder: bool, parents: bool = True, need_bytes: int = 0,
                 estimate: str = "") -> Path:
    """``path`` as a Path once it is sure it can be written: a folder to make or write in
    (``folder``) or a file to write, whose missing parent folders the writer makes (``parents``)
    or not; with ``need_bytes`` > 0, at least that much free space where it lands (``estimate``
    says how the need was estimated, for the message). FileError (exit 1) otherwise; creates nothing."""
    path = Path(path)
    if path.exists():
        if folder and not path.is_dir():
            raise FileError(path, "is a file, not a folder")
        if not folder and path.is_dir():
            raise FileError(path, "is a folder, not a file")
    target = path if folder else path.parent  # the folder that is, or holds, the output
    base = _nearest_existing(target)
    if not base.is_dir():
        raise FileError(path, f"Not a directory ({base} is a file)")
    if base != target and not parents:
        raise FileError(path, f"folder {target} does not exist")
    _probe_write(base, path)
    if need_bytes > 0:
        free = free_bytes(base)
        if need_bytes > free:
            how = f" ({estimate})" if estimate else ""
            raise FileError(path, f"needs at least about {human_bytes(need_bytes)}{how} but only "
                                  f"{human_bytes(free)} is free")
    return path


def episodes_need(episodes: int, height: int, width: int) -> tuple[int, str]:
    """``(need_bytes, estimate)`` for ``check_output`` of a run that records ``episodes`` episodes
    of H x W frames: the floor of ``episodes_floor_bytes`` and how it was reckoned."""
    need = episodes_floor_bytes(episodes, height, width)
    per = human_bytes(need / max(episodes, 1))
    return need, f"{episodes} episodes x {per}, the fewest bytes an episode of {height}x{width} frames takes"
