"""Scene specs and scene references (DESIGN §2).

Specs (``resolve_scenes``): a mesh file, a folder of meshes, a glob,
``hm3d:ROOT[:SPLIT]`` (``ROOT/SPLIT/NNNNN-ID/ID.glb``), ``mp3d:ROOT[:LIST]``
(``ROOT/ID/ID.glb``, Z-up; LIST a text file of ids) and
``procedural:N[:SEED]`` (the latest generator, v2; ``procedural-v1:`` and
``procedural-v2:`` name a version, and recorded ``procedural:1:S`` ids are v1:
see ``pixnav_data.sim.procgen.procedural``). Each resolves to ``SceneRef`` records carrying the
scene id, up axis and content hash that manifests and benchmark files store;
``SceneRef.to_dict``/``from_dict`` is their form in plan files and worker tasks.
``load_scene`` turns a reference into a ``SceneMesh``, ``find_scene`` a recorded id
and hash back into a reference.

File ids recorded without a scenes root, and bare file names typed as specs, are looked up
under ``DEFAULT_SCENES_ROOT``: the ``scenes/`` folder beside the packages, which a checkout
(or an editable install) has and a wheel does not carry; ``--scenes-root`` names another.

Loading one mesh file (``load_mesh``, the resolver confining what it reads to the
scene root, the texture checks) is ``pixnav_data.sim.meshload``; its public names
are re-exported here.
"""

from __future__ import annotations

import glob as globlib
import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from .procgen import procedural
from .errors import SceneError
from .mesh import SceneMesh
from .meshload import (BASIS_HINT, MESH_SUFFIXES, UNTEXTURED_FLAG, UNTEXTURED_GREY,  # noqa: F401 (re-exported)
                       RootedResolver, check_up, load_mesh)

#: where file scenes are found when no scenes root is given: the repository's ``scenes/``
#: (the seven real scenes, scenes/ATTRIBUTION.md); absent in a wheel's site-packages
DEFAULT_SCENES_ROOT = Path(__file__).resolve().parents[2] / "scenes"

# ---------------------------------------------------------------------------
# scene specs


@dataclass(frozen=True)
class SceneRef:
    """One scene a spec resolved to: what manifests and benchmark files record."""

    id: str
    """path relative to the scenes root (POSIX), or ``procedural:1:SEED`` (v1) / ``procedural-v2:1:SEED``"""
    kind: str
    """"file" or "procedural\""""
    path: Path | None
    """the mesh file (kind "file")"""
    seed: int | None
    """the apartment seed (kind "procedural")"""
    up: str
    """up axis of the file ("y" or "z"); procedural scenes are "y\""""
    content_hash: str
    """SHA-256 hex of the file, or of the procedural generator's frozen version string + seed"""
    split_hint: str | None = None
    """the HM3D split folder the scene came from, when the spec named one"""
    allow_untextured: bool = False
    """load the geometry even when its textures cannot be decoded"""

    @property
    def root(self) -> Path | None:
        """The scenes root the id is relative to (files the mesh refers to must lie below it):
        the resolved file path less the id's components; None for procedural scenes."""
        if self.path is None:
            return None
        depth = len(Path(self.id).parts)
        return Path(self.path).resolve().parents[depth - 1]

    def to_dict(self) -> dict:
        """The reference as plan files store it (JSON types; ``split_hint`` is not kept)."""
        return {"id": self.id, "kind": self.kind, "path": str(self.path) if self.path else None, "seed": self.seed,
                "up": self.up, "content_hash": self.content_hash, "allow_untextured": self.allow_untextured}

    @classmethod
    def from_dict(cls, d: dict) -> "SceneRef":
        """The inverse of ``to_dict`` (plans written before ``allow_untextured`` existed load as False)."""
        return cls(id=d["id"], kind=d["kind"], path=Path(d["path"]) if d["path"] else None, seed=d["seed"],
                   up=d["up"], content_hash=d["content_hash"], allow_untextured=d.get("allow_untextured", False))


_HASH_CACHE: dict[tuple, str] = {}
#: bytes read at a time when hashing a scene file
HASH_BLOCK = 1 << 20


def file_sha256(path: Path) -> str:
    """SHA-256 hex of a file, streamed (cached per path, size and mtime: scene files are large)."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _HASH_CACHE:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            while block := f.read(HASH_BLOCK):
                h.update(block)
        _HASH_CACHE[key] = h.hexdigest()
    return _HASH_CACHE[key]


def resolve_scenes(specs: list[str], up: str = "y", allow_untextured: bool = False,
                   root: str | Path | None = None) -> list[SceneRef]:
    """Resolve scene specs (DESIGN §2) into SceneRefs: joined, deduplicated, in spec order.

    ``up`` applies to plain files, folders and globs (HM3D is Y-up, MP3D Z-up).
    ``root``, when given, is the scenes root every file id is relative to;
    otherwise a folder spec, a glob's fixed prefix, a file's folder, or the
    HM3D/MP3D ROOT. Raises SceneError when a spec matches nothing or two
    different files would get the same id.
    """
    if isinstance(specs, (str, Path)):
        specs = [str(specs)]
    if not specs:
        raise SceneError("<scenes>", "no scene spec given")
    check_up(up, "--up")
    root = Path(root) if root is not None else None
    out: list[SceneRef] = []
    seen: dict[str, SceneRef] = {}
    files: set[Path] = set()
    for spec in specs:
        for ref in _resolve_one(str(spec), up, allow_untextured, root):
            if ref.path is not None:
                if ref.path.resolve() in files:
                    continue  # the same file through another spec keeps its first id
                files.add(ref.path.resolve())
            prev = seen.get(ref.id)
            if prev is None:
                seen[ref.id] = ref
                out.append(ref)
            elif (prev.path, prev.seed) != (ref.path, ref.seed):
                raise SceneError(spec, f"scene id {ref.id!r} names two different files ({prev.path}, {ref.path})")
    return out


def _resolve_one(spec: str, up: str, allow_untextured: bool, root: Path | None) -> list[SceneRef]:
    if procedural.is_procedural(spec):
        return _resolve_procedural(spec)
    if spec.startswith("hm3d:"):
        return _resolve_hm3d(spec, allow_untextured, root)
    if spec.startswith("mp3d:"):
        return _resolve_mp3d(spec, allow_untextured, root)
    p = Path(spec)
    if p.is_dir():
        files = sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in MESH_SUFFIXES)
        if not files:
            raise SceneError(spec, f"folder holds no mesh files ({', '.join(MESH_SUFFIXES)})")
        return [_file_ref(f, root or p, up, allow_untextured, spec) for f in files]
    if globlib.has_magic(spec):
        files = sorted(Path(f) for f in globlib.glob(spec, recursive=True)
                       if Path(f).is_file() and Path(f).suffix.lower() in MESH_SUFFIXES)
        if not files:
            raise SceneError(spec, "glob matches no mesh files")
        base = root or _glob_base(spec)
        return [_file_ref(f, base, up, allow_untextured, spec) for f in files]
    if p.is_file():
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise SceneError(spec, f"unsupported mesh format {p.suffix!r} (expected one of {', '.join(MESH_SUFFIXES)})")
        return [_file_ref(p, root or p.parent, up, allow_untextured, spec)]
    bare = len(p.parts) == 1 and root is None
    shipped = DEFAULT_SCENES_ROOT / p
    if bare and shipped.is_file() and p.suffix.lower() in MESH_SUFFIXES:
        return [_file_ref(shipped, DEFAULT_SCENES_ROOT, up, allow_untextured, spec)]  # a bare name: scenes/NAME
    elsewhere = f" (nor under the default scenes root {DEFAULT_SCENES_ROOT})" if bare else ""
    raise SceneError(spec, f"no such file or folder{elsewhere}, and not a hm3d:/mp3d:/procedural: spec")


def _glob_base(spec: str) -> Path:
    parts = Path(spec).parts
    fixed = []
    for part in parts:
        if globlib.has_magic(part):
            break
        fixed.append(part)
    return Path(*fixed) if fixed else Path(".")


def _file_ref(path: Path, root: Path, up: str, allow_untextured: bool, spec: str,
              split_hint: str | None = None) -> SceneRef:
    try:
        rel = path.resolve().relative_to(root.resolve())
    except ValueError:
        raise SceneError(spec, f"{path} is not under the scenes root {root}") from None
    return SceneRef(id=rel.as_posix(), kind="file", path=path, seed=None, up=up,
                    content_hash=file_sha256(path), split_hint=split_hint, allow_untextured=allow_untextured)


def _resolve_procedural(spec: str) -> list[SceneRef]:
    try:
        version, n, seed0 = procedural.parse_spec(spec)
    except ValueError as e:
        raise SceneError(spec, str(e)) from None
    return [_procedural_ref(version, s) for s in range(seed0, seed0 + n)]


def _procedural_ref(version: str, seed: int) -> SceneRef:
    return SceneRef(id=procedural.scene_id(version, seed), kind="procedural", path=None, seed=seed, up="y",
                    content_hash=procedural.scene_hash(version, seed))


def _split_root(spec: str, prefix: str) -> tuple[Path, str | None]:
    rest = spec[len(prefix):]
    if not rest:
        raise SceneError(spec, f"expected {prefix}ROOT[:...]")
    if ":" in rest and not Path(rest).exists():
        root, opt = rest.rsplit(":", 1)
        return Path(root), opt or None
    return Path(rest), None


_HM3D_DIR = re.compile(r"^\d{5}-(?P<id>[A-Za-z0-9_]+)$")


def _resolve_hm3d(spec: str, allow_untextured: bool, root: Path | None) -> list[SceneRef]:
    hroot, split = _split_root(spec, "hm3d:")
    if not hroot.is_dir():
        raise SceneError(spec, f"HM3D root {hroot} is not a folder")
    split_dirs = [hroot / split] if split else sorted(d for d in hroot.iterdir() if d.is_dir())
    if split and not split_dirs[0].is_dir():
        raise SceneError(spec, f"no split folder {split_dirs[0]}")
    refs = []
    for sdir in split_dirs:
        for sub in sorted(d for d in sdir.iterdir() if d.is_dir()):
            m = _HM3D_DIR.match(sub.name)
            if not m:
                continue
            sid = m.group("id")
            f = sub / f"{sid}.glb"
            if not f.is_file() and (sub / f"{sid}.basis.glb").is_file():
                f = sub / f"{sid}.basis.glb"  # refused at load time with the download hint
            if f.is_file():
                refs.append(_file_ref(f, root or hroot, "y", allow_untextured, spec, split_hint=sdir.name))
    if not refs:
        raise SceneError(spec, "no ROOT/SPLIT/NNNNN-ID/ID.glb scenes found")
    return refs


def _resolve_mp3d(spec: str, allow_untextured: bool, root: Path | None) -> list[SceneRef]:
    mroot, listfile = _split_root(spec, "mp3d:")
    if not mroot.is_dir():
        raise SceneError(spec, f"MP3D root {mroot} is not a folder")
    if listfile:
        lp = Path(listfile)
        if not lp.is_file():
            raise SceneError(spec, f"scene list {lp} does not exist")
        ids = [ln.strip() for ln in lp.read_text().splitlines() if ln.strip() and not ln.strip().startswith("#")]
    else:
        ids = sorted(d.name for d in mroot.iterdir() if (d / f"{d.name}.glb").is_file())
    refs = []
    for sid in ids:
        f = mroot / sid / f"{sid}.glb"
        if not f.is_file():
            raise SceneError(spec, f"listed scene {sid!r} has no {f}")
        refs.append(_file_ref(f, root or mroot, "z", allow_untextured, spec))
    if not refs:
        raise SceneError(spec, "no ROOT/ID/ID.glb scenes found")
    return refs


def load_scene(ref: SceneRef) -> SceneMesh:
    """Load the scene a SceneRef names, with its id and hash; SceneError if the file changed."""
    if ref.kind == "procedural":
        mesh = procedural.generate(procedural.version_of(ref.id), ref.seed)
    else:
        mesh = load_mesh(ref.path, up=ref.up, allow_untextured=ref.allow_untextured, root=ref.root)
        if mesh.content_hash != ref.content_hash:
            raise SceneError(ref.path, "file changed since its scene spec was resolved (content hash differs)")
    mesh.id, mesh.up, mesh.content_hash = ref.id, ref.up, ref.content_hash
    return mesh


def find_scene(scene_id: str, content_hash: str, scenes_root: str | Path | None,
               up: str = "y", allow_untextured: bool = False) -> SceneRef:
    """The SceneRef for a recorded scene id and hash (benchmark files, manifests).

    File ids are looked up under ``scenes_root`` (``--scenes-root``), or under
    ``DEFAULT_SCENES_ROOT`` when it is None; SceneError when the file is missing or its
    SHA-256 differs from the recorded one.
    """
    if procedural.is_procedural(scene_id):
        try:
            version, seed = procedural.parse_id(scene_id)
        except ValueError as e:
            raise SceneError(scene_id, str(e)) from None
        ref = _procedural_ref(version, seed)
        if ref.content_hash != content_hash:
            raise SceneError(scene_id, f"content hash differs: recorded {content_hash[:12]}, generator {version} "
                                       f"makes {ref.content_hash[:12]}")
        return ref
    root = Path(scenes_root) if scenes_root is not None else DEFAULT_SCENES_ROOT
    path = root / scene_id
    if not path.is_file():
        where = (f"--scenes-root {scenes_root}" if scenes_root is not None else
                 f"the default scenes root {root} (a checkout's scenes/): give --scenes-root DIR")
        raise SceneError(path, f"scene {scene_id!r} not found under {where}")
    ref = _file_ref(path, root, up, allow_untextured, str(path))
    if ref.content_hash != content_hash:
        raise SceneError(path, f"content hash differs: recorded {content_hash[:12]}, file has {ref.content_hash[:12]}")
    return ref

