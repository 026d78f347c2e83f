"""Loading mesh files into one world-frame ``SceneMesh`` (``load_mesh``).

glTF/GLB, OBJ(+MTL) and PLY are read through trimesh and flattened: node
transforms applied, all geometries concatenated, textures deduplicated. Appearance
comes from UV textures, vertex colours or flat material colours; a face's corner
colour is its material colour factor times its vertex colour, and a textured face
is drawn as texture x corner colour. Files a mesh refers to (MTL libraries,
textures, glTF buffers) are read only from below the scene's root
(``RootedResolver``).

Scene specs, ``SceneRef`` and ``load_scene`` live in ``pixnav_data.sim.scenes``,
which re-exports the public names of this module.

Symbols: V vertices, F faces, h x w texture size.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import re
import struct
import warnings
from pathlib import Path

import numpy as np

from pixnav_core.errors import one_line

from .errors import SceneError
from .mesh import SceneMesh

MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply")
"""File name endings ``load_mesh`` reads (case-insensitive)."""
UNTEXTURED_GREY = 0.7
"""Corner colour of a face with no material, texture or vertex colour at all."""
UNTEXTURED_FLAG = "--allow-untextured"
"""The command-line flag that loads a mesh without the textures it cannot have
(``allow_untextured=True`` in Python)."""
BASIS_HINT = (
    "its textures are Basis-compressed, which trimesh cannot decode; download the "
    f"non-basis HM3D meshes (hm3d-<split>-glb-v0.2) instead, or pass {UNTEXTURED_FLAG} "
    "to load the geometry only"
)
_BASIS_EXTENSIONS = ("KHR_texture_basisu", "GOOGLE_texture_basis")
Z_UP_TO_Y_UP = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=np.float64)
"""(x, y, z) Z-up -> (x, z, -y) Y-up: a -90 degree turn about X (what Habitat does to MP3D)."""
_WARNED: set[str] = set()


# ---------------------------------------------------------------------------
# loading


def load_mesh(path: str | Path, up: str = "y", allow_untextured: bool = False,
              root: str | Path | None = None) -> SceneMesh:
    """Load one mesh file into a Y-up ``SceneMesh`` (id = file name, hash = SHA-256).

    ``up="z"`` rotates a Z-up file so that its Z axis becomes Y. Files the mesh
    refers to (MTL libraries, textures, glTF buffers) are read from anywhere below
    ``root`` (default: the mesh's own folder), so a dataset-style layout whose MTL
    says ``map_Kd ../../texture/x.jpg`` loads when ``root`` is the dataset folder;
    a reference that leaves ``root``, or is an absolute path, is refused. Raises
    ``SceneError`` (one line, naming the file) for a missing, unreadable,
    non-mesh or empty file, and for referenced textures that cannot be found or
    decoded unless ``allow_untextured`` (then it warns once per file and loads what it can).
    """
    path = Path(path)
    check_up(up, path)
    root = Path(root) if root is not None else path.parent
    if not path.resolve().is_relative_to(root.resolve()):
        raise SceneError(path, f"is not under its scene root {root}")
    if not path.is_file():
        raise SceneError(path, "no such file")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise SceneError(path, f"unsupported mesh format {path.suffix!r} (expected one of {', '.join(MESH_SUFFIXES)})")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SceneError(path, f"cannot read: {e.strerror or e}") from None
    if not data:
        raise SceneError(path, "empty file")
    content_hash = hashlib.sha256(data).hexdigest()

    referenced = None  # images or texture maps the file asks for, to check against what decoded
    texture_files: dict[str, str] = {}  # OBJ material name -> its map_Kd file as the MTL writes it
    file_type = suffix[1:]
    if suffix in (".glb", ".gltf"):
        header, data = _gltf_header(path, data)
        if _is_basis(path, header):
            if not allow_untextured:
                raise SceneError(path, BASIS_HINT)
            _warn_once(path, "Basis-compressed textures skipped (allow_untextured): geometry and flat colours only")
            data = _strip_gltf_textures(header, data, binary=suffix == ".glb")
        else:
            referenced = _gltf_texture_images(header)
    elif suffix == ".obj":
        texture_files = _obj_texture_maps(path, data)
        referenced = set(texture_files)

    resolver = RootedResolver(path, root)
    scene = _trimesh_load(path, data, file_type, resolver)
    mesh = _flatten(scene, path, up, allow_untextured, referenced, texture_files, resolver)
    mesh.id, mesh.up, mesh.content_hash, mesh.source = path.name, up, content_hash, str(path)
    return mesh


def check_up(up: str, where) -> None:
    if up not in ("y", "z"):
        raise SceneError(where, f"up must be 'y' or 'z', got {up!r}")


class RootedResolver:
    """trimesh's file resolver for the files a mesh refers to, confined to a scene root.

    trimesh's own ``FilePathResolver`` refuses every name that leaves the mesh's
    folder, so the common dataset layout ``obj/a/a.obj`` + ``texture/x.jpg``
    (MTL: ``map_Kd ../../texture/x.jpg``) loads untextured. This one reads any
    existing file below ``root`` (the scene's root folder or ``--scenes-root``),
    relative names resolved from the mesh's folder, and refuses absolute names and
    names that resolve outside ``root`` (symbolic links followed). Like trimesh's it
    falls back to the bare file name in the mesh's folder. Each name it could not
    serve is kept in ``problems`` (name -> why), for the error that names it."""

    def __init__(self, mesh_path: Path, root: Path):
        self.parent = Path(mesh_path).resolve().parent
        self.root = Path(root).resolve()
        self.file_path = str(mesh_path)
        self.file_name = Path(mesh_path).name
        self.problems: dict[str, str] = {}

    def resolve(self, name: str) -> Path:
        """The file ``name`` refers to; ValueError naming why it is refused or missing."""
        name = name.strip()
        if Path(name).is_absolute() or re.match(r"^[A-Za-z]:[\\/]", name):
            raise ValueError(f"is an absolute path; only files below the scene root {self.root} are read")
        target = (self.parent / name.replace("\\", "/")).resolve()
        if not target.is_relative_to(self.root):
            raise ValueError(f"resolves to {target}, outside the scene root {self.root} (refused: name a "
                             "folder holding both as the scene spec, or that folder as --scenes-root)")
        if not target.is_file():
            fallback = self.parent / Path(name.replace("\\", "/")).name
            if fallback.is_file():
                return fallback
            raise ValueError(f"not found at {target}")
        return target

    def get(self, name: str) -> bytes:
        try:
            return self.resolve(name).read_bytes()
        except (ValueError, OSError) as e:
            why = str(e) if isinstance(e, ValueError) else f"cannot be read ({e.strerror or e})"
            self.problems.setdefault(name.strip(), why)
            raise

    def __getitem__(self, name: str) -> bytes:
        return self.get(name)

    def get_base(self) -> str:
        return str(self.parent)

    def namespaced(self, namespace: str) -> "RootedResolver":
        """The same root, names resolved from ``namespace`` below the mesh's folder."""
        sub = RootedResolver(self.parent / namespace / "_", self.root)
        sub.problems = self.problems
        return sub

    def keys(self):
        for p in self.parent.rglob("*"):
            if p.is_file():
                yield p.relative_to(self.parent).as_posix()

    def write(self, name: str, data) -> None:
        raise PermissionError(f"{name}: the scene loader never writes")


def _trimesh_load(path: Path, data: bytes, file_type: str, resolver: RootedResolver):
    import io

    import trimesh

    try:
        return trimesh.load_scene(io.BytesIO(data), file_type=file_type, resolver=resolver, process=False)
    except Exception as e:  # trimesh raises anything from KeyError to struct.error on bad input
        raise SceneError(path, f"not a readable {file_type.upper()} mesh ({one_line(e)})") from None


def _gltf_header(path: Path, data: bytes) -> tuple[dict, bytes]:
    """The glTF JSON header of a .glb or .gltf file; SceneError when it is not glTF."""
    try:
        if path.suffix.lower() == ".gltf":
            return json.loads(data.decode("utf-8")), data
        if len(data) < 20 or data[:4] != b"glTF":
            raise SceneError(path, "not a binary glTF file (bad magic)")
        length, ctype = struct.unpack("<II", data[12:20])
        if ctype != 0x4E4F534A:  # 'JSON'
            raise SceneError(path, "not a binary glTF file (first chunk is not JSON)")
        return json.loads(data[20 : 20 + length].decode("utf-8")), data
    except (UnicodeDecodeError, json.JSONDecodeError, struct.error) as e:
        raise SceneError(path, f"not a readable glTF file ({type(e).__name__})") from None


def _is_basis(path: Path, header: dict) -> bool:
    if path.name.lower().endswith(".basis.glb"):
        return True
    used = set(header.get("extensionsUsed", [])) | set(header.get("extensionsRequired", []))
    if used & set(_BASIS_EXTENSIONS):
        return True
    return any("basis" in str(im.get("mimeType", "")) for im in header.get("images", []))


def _gltf_texture_images(header: dict) -> set[int]:
    """Indices of the images that the base colour of a used material refers to."""
    materials, textures = header.get("materials", []), header.get("textures", [])
    used = {p.get("material") for m in header.get("meshes", []) for p in m.get("primitives", [])}
    images = set()
    for mi in used:
        if mi is None or not 0 <= mi < len(materials):
            continue
        ref = materials[mi].get("pbrMetallicRoughness", {}).get("baseColorTexture")
        if ref is None or not 0 <= ref.get("index", -1) < len(textures):
            continue
        tex = textures[ref["index"]]
        src = tex.get("source")
        for ext in tex.get("extensions", {}).values():
            if isinstance(ext, dict) and "source" in ext:
                src = ext["source"]
        if src is not None:
            images.add(int(src))
    return images


def _strip_gltf_textures(header: dict, data: bytes, binary: bool) -> bytes:
    """The same glTF without images, textures and texture references (geometry and colours kept)."""
    header = json.loads(json.dumps(header))
    for key in ("images", "textures", "samplers"):
        header.pop(key, None)
    for key in ("extensionsUsed", "extensionsRequired"):
        if key in header:
            header[key] = [e for e in header[key] if e not in _BASIS_EXTENSIONS]
    for mat in header.get("materials", []):
        for k in [k for k in mat if k.endswith("Texture")]:
            del mat[k]
        pbr = mat.get("pbrMetallicRoughness", {})
        for k in [k for k in pbr if k.endswith("Texture")]:
            del pbr[k]
    text = json.dumps(header).encode("utf-8")
    if not binary:
        return text
    text += b" " * (-len(text) % 4)
    (json_len,) = struct.unpack("<I", data[12:16])
    rest = data[20 + json_len :]  # the BIN chunk (if any), unchanged
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


def _obj_texture_maps(path: Path, data: bytes) -> dict[str, str]:
    """The used OBJ materials whose MTL gives a ``map_Kd`` texture: name -> the file as written."""
    used = {m.strip().decode("utf-8", "replace") for m in re.findall(rb"^usemtl[ \t]+([^\r\n]+)", data, re.M)}
    maps: dict[str, str] = {}
    for lib in re.findall(rb"^mtllib[ \t]+([^\r\n]+)", data, re.M):
        mtl = path.parent / lib.strip().decode("utf-8", "replace")
        if not mtl.is_file():
            continue  # a missing MTL means no material at all: flat grey, like any viewer shows it
        name = None
        for line in mtl.read_text(errors="replace").splitlines():
            parts = line.strip().split(None, 1)
            if not parts:
                continue
            if parts[0] == "newmtl":
                name = parts[1].strip() if len(parts) > 1 else ""
            elif parts[0].lower() == "map_kd" and name is not None and len(parts) > 1:
                maps[name] = parts[1].strip()
    return {k: v for k, v in maps.items() if k in used} if used else maps


def _flatten(scene, path: Path, up: str, allow_untextured: bool, referenced,
             texture_files: dict[str, str], resolver: RootedResolver) -> SceneMesh:
    """Concatenate every geometry instance of a trimesh Scene in world coordinates."""
    import trimesh

    verts, faces, colors, face_tex, uvs = [], [], [], [], []
    textures: list[np.ndarray] = []
    by_image: dict[int, int] = {}  # id(PIL image) -> texture index
    by_digest: dict[bytes, int] = {}
    decoded_names: set[str] = set()
    failed = 0
    offset = 0
    rot = Z_UP_TO_Y_UP if up == "z" else None
    for node in scene.graph.nodes_geometry:
        transform, gname = scene.graph[node]
        geom = scene.geometry.get(gname)
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        v = np.asarray(geom.vertices, dtype=np.float64) @ transform[:3, :3].T + transform[:3, 3]
        if rot is not None:
            v = v @ rot.T
        f = np.asarray(geom.faces, dtype=np.int64)
        corner, image, uv, name = _appearance(geom, f)
        tex_index = -1
        if image is not None and uv is not None:
            tex_index = by_image.get(id(image), -2)
            if tex_index == -2:
                arr = _decode_image(image)
                if arr is None:
                    failed += 1
                    tex_index = -1
                else:
                    tex_index = _dedup(arr, textures, by_digest)
                by_image[id(image)] = tex_index
            if tex_index >= 0:
                decoded_names.add(name)
        verts.append(v)
        faces.append(f + offset)
        colors.append(np.asarray(corner, dtype=np.float32))
        face_tex.append(np.full(len(f), tex_index, dtype=np.int32))
        uvs.append(uv[f].astype(np.float32) if tex_index >= 0 else np.zeros((len(f), 3, 2), np.float32))
        offset += len(v)
    if not faces:
        raise SceneError(path, "the mesh has no faces")

    missing = _missing_textures(referenced, by_image, textures, decoded_names, failed)
    if missing:
        what = _texture_problem(missing, referenced, texture_files, decoded_names, resolver)
        if not allow_untextured:
            raise SceneError(path, f"{what}; pass {UNTEXTURED_FLAG} to load without it")
        _warn_once(path, f"{what} ({UNTEXTURED_FLAG}): those parts are flat-coloured")
    textured = any(t.size and (t >= 0).any() for t in face_tex)
    return SceneMesh(
        vertices=np.concatenate(verts).astype(np.float32),
        faces=np.concatenate(faces).astype(np.int32),
        corner_colors=np.concatenate(colors),
        face_texture=np.concatenate(face_tex),
        face_uv=np.concatenate(uvs) if textured else None,
        textures=textures,
    )


def _texture_problem(missing: int, referenced, texture_files: dict[str, str], decoded_names: set[str],
                     resolver: RootedResolver) -> str:
    """One line on the first texture that did not come back: its file, and whether it was
    refused, not found or not decodable (with how many more failed)."""
    more = f" (and {missing - 1} more)" if missing > 1 else ""
    names = sorted(set(texture_files) - decoded_names) if texture_files else []
    for name in names:
        written = texture_files[name]
        why = resolver.problems.get(written.strip())
        if why is None:
            try:
                why = f"{resolver.resolve(written)} could not be decoded"
            except ValueError as e:  # trimesh asked for another spelling; say where this one leads
                why = str(e)
        return f"texture {written!r} of material {name!r}: {why}{more}"
    if resolver.problems:
        written, why = next(iter(resolver.problems.items()))
        return f"referenced file {written!r}: {why}{more}"
    hint = "" if importlib.util.find_spec("PIL") else " (Pillow is not installed: pip install pillow)"
    return f"{missing} referenced texture(s) could not be decoded{hint}"


def _dedup(arr: np.ndarray, textures: list, by_digest: dict) -> int:
    """Index of ``arr`` in ``textures``, appending it unless an identical image is there already.

    Images are hashed only when another of the same shape exists (hashing every
    texture of a 150 MB scene would cost more than the duplicates it finds)."""
    same_shape = [i for i, t in enumerate(textures) if t.shape == arr.shape]
    if not same_shape:
        textures.append(arr)
        return len(textures) - 1
    for i in same_shape:
        if i not in by_digest.values():
            by_digest[_digest(textures[i])] = i
    key = _digest(arr)
    if key not in by_digest:
        by_digest[key] = len(textures)
        textures.append(arr)
    return by_digest[key]


def _digest(arr: np.ndarray) -> bytes:
    return hashlib.blake2b(arr.tobytes(), digest_size=16).digest() + repr(arr.shape).encode()


def _missing_textures(referenced, by_image, textures, decoded_names, failed) -> int:
    """How many of the textures the file refers to did not come back."""
    if referenced is None:
        return failed
    if referenced and all(isinstance(r, int) for r in referenced):  # glTF image indices
        decoded = sum(1 for i in by_image.values() if i >= 0)
        return max(len(referenced) - decoded, failed)
    return max(len(set(referenced) - decoded_names), failed)  # OBJ material names


def _appearance(geom, f: np.ndarray):
    """(corner colours (F, 3, 3), image or None, uv (V, 2) or None, material name) of one geometry."""
    visual = geom.visual
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        mat = visual.material
        image, factor = None, np.ones(3)
        if hasattr(mat, "baseColorTexture"):  # PBRMaterial
            image = mat.baseColorTexture
            if mat.baseColorFactor is not None:
                factor = _rgb(mat.baseColorFactor)
        else:  # SimpleMaterial (OBJ): Kd is the colour factor
            image = getattr(mat, "image", None)
            if getattr(mat, "diffuse", None) is not None:
                factor = _rgb(mat.diffuse)
        vcol = visual.vertex_attributes.get("color") if hasattr(visual, "vertex_attributes") else None
        corner = factor * _rgb(vcol)[f] if vcol is not None and len(vcol) == len(geom.vertices) else \
            np.broadcast_to(factor, (len(f), 3, 3))
        uv = None if visual.uv is None or len(visual.uv) != len(geom.vertices) else np.asarray(visual.uv)
        return corner, image, uv, str(getattr(mat, "name", ""))
    if kind == "vertex":
        return _rgb(visual.vertex_colors)[f], None, None, ""
    if kind == "face":
        return np.repeat(_rgb(visual.face_colors)[:, None, :], 3, axis=1), None, None, ""
    return np.full((len(f), 3, 3), UNTEXTURED_GREY), None, None, ""


def _rgb(color) -> np.ndarray:
    """uint8 or float RGB(A) -> float RGB in [0, 1]."""
    c = np.asarray(color)
    c = c[..., :3].astype(np.float64)
    if np.asarray(color).dtype.kind in "ui" or c.max(initial=0) > 1.0:
        c = c / 255.0
    return np.clip(c, 0.0, 1.0)


def _decode_image(image) -> np.ndarray | None:
    """A PIL image (as trimesh leaves it, still undecoded) -> (h, w, 3) uint8 RGB, or None."""
    fp = getattr(image, "fp", None)
    blob = fp.getvalue() if hasattr(fp, "getvalue") else None
    if blob is not None:  # OpenCV decodes PNG about twice as fast as Pillow (DESIGN §2: codecs via OpenCV)
        import cv2

        arr = cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR)
        if arr is not None and arr.ndim == 3:
            return np.ascontiguousarray(arr[:, :, ::-1])
    try:
        return np.ascontiguousarray(np.asarray(image.convert("RGB"), dtype=np.uint8))
    except Exception:
        return None


def _warn_once(path, message: str) -> None:
    key = f"{Path(path).resolve()}|{message}"
    if key in _WARNED:
        return
    _WARNED.add(key)
    warnings.warn(f"{path}: {message}", stacklevel=3)
