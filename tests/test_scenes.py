"""Scene loading and scene specs: tiny meshes written with trimesh in tmp folders
(textured GLB with a node graph, OBJ+MTL with a texture, PLY with vertex colours,
Z-up OBJ, HM3D/MP3D layouts, a Basis GLB), bad inputs, hashes, and the shared
scenes loading with their textures."""

from __future__ import annotations

import hashlib
import json
import struct
import warnings

import numpy as np
import pytest
import trimesh
from PIL import Image

from pixnav_data.sim.errors import SceneError
from pixnav_data.sim.procgen.v1 import procedural_hash
from pixnav_data.sim.procgen.v2 import procedural_hash as procedural_hash_v2
from pixnav_data.sim.scenes import find_scene, load_mesh, load_scene, resolve_scenes

CHECKER = np.zeros((8, 8, 3), np.uint8)
CHECKER[:4, :, 0] = 255  # top half red, bottom half blue
CHECKER[4:, :, 2] = 255


def textured_quad(factor=(255, 255, 255, 255)) -> trimesh.Trimesh:
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    mat = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(CHECKER), baseColorFactor=factor)
    return trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=uv, material=mat), process=False)


def write_glb(path, with_texture=True):
    """Two instances of one textured quad (translated by +2 x and +5 z) and a flat-coloured box."""
    scene = trimesh.Scene()
    quad = textured_quad() if with_texture else trimesh.Trimesh(textured_quad().vertices, textured_quad().faces)
    scene.add_geometry(quad, geom_name="quad", transform=trimesh.transformations.translation_matrix([2, 0, 0]))
    scene.add_geometry(quad, geom_name="quad", transform=trimesh.transformations.translation_matrix([0, 0, 5]))
    box = trimesh.creation.box((1, 1, 1))
    box.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(
        baseColorFactor=(128, 64, 255, 255)))
    scene.add_geometry(box, geom_name="box")
    path.write_bytes(scene.export(file_type="glb"))
    return path


def glb_parts(data: bytes):
    (jl,) = struct.unpack("<I", data[12:16])
    return json.loads(data[20:20 + jl]), data[20 + jl:]


def glb_join(header: dict, rest: bytes) -> bytes:
    text = json.dumps(header).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


def write_obj_mtl(folder, name="room", z_up=False):
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(CHECKER).save(folder / "tex.png")
    (folder / f"{name}.mtl").write_text("newmtl mat0\nKd 1.0 0.5 0.5\nmap_Kd tex.png\n")
    top = "0 0 2" if z_up else "0 2 0"
    (folder / f"{name}.obj").write_text(
        f"mtllib {name}.mtl\nv 0 0 0\nv 1 0 0\nv {top}\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl mat0\nf 1/1 2/2 3/3\n")
    return folder / f"{name}.obj"


def write_ply(path):
    m = trimesh.creation.box((1, 1, 1))
    m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.tile([0, 255, 0, 255], (len(m.vertices), 1)))
    path.write_bytes(m.export(file_type="ply"))
    return path


# --- loading -----------------------------------------------------------------


def test_glb_textures_node_transforms_and_colour_factors(tmp_path):
    m = load_mesh(write_glb(tmp_path / "s.glb"))
    assert m.num_faces == 2 + 2 + 12 and len(m.textures) == 1  # the shared image once
    tex = m.textures[0]
    assert tex.shape == (8, 8, 3) and tex.dtype == np.uint8
    np.testing.assert_array_equal(tex[0, 0], [255, 0, 0])  # row 0 is the top of the image
    quads = m.face_texture == 0
    assert quads.sum() == 4 and (m.face_texture[~quads] == -1).all()
    centres = m.triangles[quads].mean(1)
    assert (centres[:, 0] > 2.0).sum() == 2  # one instance moved +2 x
    assert np.isclose(centres[:, 2], 5.0).sum() == 2  # instance moved +5 z
    assert m.face_uv.shape == (m.num_faces, 3, 2) and m.face_uv[quads].max() == pytest.approx(1.0)
    np.testing.assert_allclose(m.corner_colors[~quads], np.broadcast_to([128 / 255, 64 / 255, 1.0], (12, 3, 3)),
                               atol=1e-3)
    assert m.content_hash == hashlib.sha256((tmp_path / "s.glb").read_bytes()).hexdigest()


def test_obj_mtl_texture_and_kd_factor(tmp_path):
    m = load_mesh(write_obj_mtl(tmp_path / "obj"))
    assert m.num_faces == 1 and len(m.textures) == 1 and m.face_texture[0] == 0
    np.testing.assert_array_equal(m.textures[0][7, 0], [0, 0, 255])
    np.testing.assert_allclose(m.corner_colors[0, 0], [1.0, 0.5, 0.5], atol=1e-2)
    np.testing.assert_allclose(sorted(map(tuple, m.face_uv[0])), [(0, 0), (0, 1), (1, 0)], atol=1e-6)


def test_identical_images_are_stored_once(tmp_path):
    obj = write_obj_mtl(tmp_path / "obj")
    (tmp_path / "obj" / "room.mtl").write_text("newmtl mat0\nmap_Kd tex.png\nnewmtl mat1\nKd 0.2 0.2 0.2\nmap_Kd tex.png\n")
    obj.write_text(obj.read_text() + "v 0 0 1\nusemtl mat1\nf 1/1 2/2 4/3\n")
    m = load_mesh(obj)
    assert m.num_faces == 2 and len(m.textures) == 1 and (m.face_texture == 0).all()
    assert not np.allclose(m.corner_colors[0], m.corner_colors[1])  # the Kd factors stay per face


def test_obj_missing_texture_is_an_error_unless_allowed(tmp_path):
    obj = write_obj_mtl(tmp_path / "obj")
    (tmp_path / "obj" / "tex.png").unlink()
    with pytest.raises(SceneError) as e:
        load_mesh(obj)
    msg = str(e.value)
    assert "'tex.png'" in msg and f"not found at {(tmp_path / 'obj' / 'tex.png').resolve()}" in msg
    assert "--allow-untextured" in msg and "Pillow" not in msg and "\n" not in msg
    with pytest.warns(UserWarning, match="tex.png.*not found"):
        m = load_mesh(obj, allow_untextured=True)
    assert (m.face_texture == -1).all()


def test_obj_undecodable_texture_names_the_file_and_the_flag(tmp_path):
    obj = write_obj_mtl(tmp_path / "obj")
    (tmp_path / "obj" / "tex.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 64)
    with pytest.raises(SceneError, match=r"'tex.png'.*tex\.png could not be decoded; pass --allow-untextured"):
        load_mesh(obj)


# A dataset-style layout: one folder per object, textures in a shared sibling folder.
STRIPES = np.zeros((4, 4, 3), np.uint8)
STRIPES[:, :2] = (10, 200, 30)  # left half green, right half magenta: neither is the grey fallback
STRIPES[:, 2:] = (220, 20, 180)


def write_dataset_layout(root, map_kd="../../texture/t.png"):
    """``root/obj/a/a.obj`` + ``a.mtl`` whose ``map_Kd`` climbs to ``root/texture/t.png``: one
    4 x 4 m floor quad at y = 0, u along +x."""
    (root / "obj" / "a").mkdir(parents=True)
    (root / "texture").mkdir()
    Image.fromarray(STRIPES).save(root / "texture" / "t.png")
    (root / "obj" / "a" / "a.mtl").write_text(f"newmtl m\nKd 1 1 1\nmap_Kd {map_kd}\n")
    (root / "obj" / "a" / "a.obj").write_text(
        "mtllib a.mtl\nv -2 0 -2\nv 2 0 -2\nv 2 0 2\nv -2 0 2\nvt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\n"
        "usemtl m\nf 1/1 4/4 3/3\nf 1/1 3/3 2/2\n")
    return root / "obj" / "a" / "a.obj"


def test_texture_climbing_out_of_the_obj_folder_loads_below_the_scene_root(tmp_path):
    from pixnav_data.sim.config import SimConfig
    from pixnav_data.sim.render import Renderer

    obj = write_dataset_layout(tmp_path / "ds")
    m = load_mesh(obj, root=tmp_path / "ds")
    assert len(m.textures) == 1 and (m.face_texture == 0).all()
    np.testing.assert_array_equal(m.textures[0], STRIPES)
    (ref,) = resolve_scenes([str(tmp_path / "ds")])  # a folder spec: the folder is the scenes root
    assert ref.id == "obj/a/a.obj" and ref.root == (tmp_path / "ds").resolve()
    scene = load_scene(ref)
    assert len(scene.textures) == 1
    # Looking straight down from above the middle, the left of the image is x < 0 (green) and the right
    # x > 0 (magenta): the rendered colours come from the PNG.
    cfg = SimConfig(height=40, width=40)
    rgb, _ = Renderer(scene, cfg).render(np.array([[0.0, 1.0, 0.0]]), np.zeros(1), np.array([-np.pi / 2]))
    left, right = rgb[0, 15:25, 5:15].reshape(-1, 3).mean(0), rgb[0, 15:25, 25:35].reshape(-1, 3).mean(0)
    assert left[1] > 2 * left[0] and left[1] > 2 * left[2]  # green
    assert right[0] > 2 * right[1] and right[2] > 2 * right[1]  # magenta


def test_texture_paths_escaping_the_scene_root_are_refused(tmp_path):
    obj = write_dataset_layout(tmp_path / "ds")
    # a single-file spec's root is the file's folder: ../../texture leaves it
    (ref,) = resolve_scenes([str(obj)])
    with pytest.raises(SceneError) as e:
        load_scene(ref)
    msg = str(e.value)
    assert "'../../texture/t.png'" in msg and "outside the scene root" in msg and "refused" in msg
    assert "--allow-untextured" in msg and "\n" not in msg
    # climbing above the dataset folder is refused even though the file exists there
    Image.fromarray(STRIPES).save(tmp_path / "secret.png")
    (tmp_path / "ds" / "obj" / "a" / "a.mtl").write_text("newmtl m\nmap_Kd ../../../secret.png\n")
    with pytest.raises(SceneError, match=r"'../../../secret.png'.*resolves to .*secret.png, outside the scene root"):
        load_mesh(obj, root=tmp_path / "ds")
    # so is an absolute path, wherever it points
    (tmp_path / "ds" / "obj" / "a" / "a.mtl").write_text(f"newmtl m\nmap_Kd {(tmp_path / 'ds' / 'texture' / 't.png').resolve()}\n")
    with pytest.raises(SceneError, match="is an absolute path"):
        load_mesh(obj, root=tmp_path / "ds")
    with pytest.warns(UserWarning, match="absolute path"):
        assert (load_mesh(obj, root=tmp_path / "ds", allow_untextured=True).face_texture == -1).all()
    with pytest.raises(SceneError, match="not under its scene root"):
        load_mesh(obj, root=tmp_path / "elsewhere")


def test_ply_vertex_colours(tmp_path):
    m = load_mesh(write_ply(tmp_path / "c.ply"))
    assert m.num_faces == 12 and m.face_uv is None and not m.textures
    np.testing.assert_allclose(m.corner_colors, np.broadcast_to([0, 1, 0], (12, 3, 3)), atol=1e-6)


def test_z_up_obj_lands_y_up(tmp_path):
    obj = write_obj_mtl(tmp_path / "z", z_up=True)
    y_up = load_mesh(obj, up="y")
    z_up = load_mesh(obj, up="z")
    assert y_up.vertices[:, 2].max() == pytest.approx(2.0)
    assert z_up.vertices[:, 1].max() == pytest.approx(2.0) and z_up.up == "z"
    np.testing.assert_allclose(z_up.vertices[:, 2], -y_up.vertices[:, 1], atol=1e-6)  # right-handed turn
    with pytest.raises(SceneError, match="up must be"):
        load_mesh(obj, up="x")


def test_untextured_mesh_is_flat_grey_not_an_error(tmp_path):
    p = tmp_path / "plain.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    m = load_mesh(p)
    assert m.num_faces == 1 and (m.face_texture == -1).all()
    assert np.allclose(m.corner_colors, m.corner_colors[0, 0, 0]) and 0.3 < m.corner_colors[0, 0, 0] < 0.9


def make_basis(src: bytes) -> bytes:
    header, rest = glb_parts(src)
    header["extensionsUsed"] = header.get("extensionsUsed", []) + ["GOOGLE_texture_basis"]
    for t in header["textures"]:
        t["extensions"] = {"GOOGLE_texture_basis": {"source": t.pop("source")}}
    for im in header["images"]:
        im["mimeType"] = "image/x-basis"
    return glb_join(header, rest)


def test_basis_glb_refused_with_download_hint_and_allow_untextured(tmp_path):
    src = write_glb(tmp_path / "src.glb").read_bytes()
    p = tmp_path / "ABC.basis.glb"
    p.write_bytes(make_basis(src))
    with pytest.raises(SceneError, match=r"hm3d-<split>-glb-v0\.2") as e:
        load_mesh(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)
    with pytest.warns(UserWarning, match="Basis"):
        m = load_mesh(p, allow_untextured=True)
    assert m.num_faces == 16 and not m.textures and (m.face_texture == -1).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once per file per process
        load_mesh(p, allow_untextured=True)


def test_glb_with_undecodable_texture_is_not_silently_grey(tmp_path):
    src = write_glb(tmp_path / "src.glb").read_bytes()
    header, rest = glb_parts(src)
    bv = header["bufferViews"][header["images"][0]["bufferView"]]
    start = 8 + bv.get("byteOffset", 0)  # rest starts with the BIN chunk header
    bad = bytearray(rest)
    bad[start + 16:start + bv["byteLength"]] = b"\x00" * (bv["byteLength"] - 16)  # keep the PNG signature
    p = tmp_path / "bad.glb"
    p.write_bytes(glb_join(header, bytes(bad)))
    with pytest.raises(SceneError, match="could not be decoded"):
        load_mesh(p)
    with pytest.warns(UserWarning):
        assert load_mesh(p, allow_untextured=True).num_faces == 16


@pytest.mark.parametrize("case", ["missing", "text_as_glb", "bad_suffix", "empty_file", "no_faces", "truncated"])
def test_bad_inputs_raise_one_line_scene_errors(tmp_path, case):
    p = tmp_path / "x.glb"
    if case == "text_as_glb":
        p.write_text("hello, I am not a mesh\n")
    elif case == "bad_suffix":
        p = tmp_path / "x.stl3"
        p.write_text("solid")
    elif case == "empty_file":
        p.write_bytes(b"")
    elif case == "no_faces":
        p = tmp_path / "x.obj"
        p.write_text("v 0 0 0\nv 1 0 0\n")
    elif case == "truncated":
        p.write_bytes(write_glb(tmp_path / "ok.glb").read_bytes()[:300])
    with pytest.raises(SceneError) as e:
        load_mesh(p)
    msg = str(e.value)
    assert str(p) in msg and "\n" not in msg


# --- specs -------------------------------------------------------------------


def test_file_folder_glob_specs_ids_hashes_and_dedup(tmp_path):
    root = tmp_path / "scenes"
    (root / "a").mkdir(parents=True)
    a = write_glb(root / "a" / "one.glb")
    b = write_ply(root / "two.ply")
    write_obj_mtl(root / "c", name="three")
    (root / "notes.txt").write_text("not a mesh")
    refs = resolve_scenes([str(root)])
    assert [r.id for r in refs] == ["a/one.glb", "c/three.obj", "two.ply"]
    assert all(r.kind == "file" and r.up == "y" for r in refs)
    assert refs[0].content_hash == hashlib.sha256(a.read_bytes()).hexdigest()
    assert [r.id for r in resolve_scenes([str(b)])] == ["two.ply"]
    assert [r.id for r in resolve_scenes([str(root / "**" / "*.glb")])] == ["a/one.glb"]
    joined = resolve_scenes([str(b), str(root), "procedural:2:7", str(a), "procedural:1:8"])
    assert [r.id for r in joined] == ["two.ply", "a/one.glb", "c/three.obj", "procedural-v2:1:7",
                                          "procedural-v2:1:8"]
    with_root = resolve_scenes([str(a)], root=root, up="z", allow_untextured=True)
    assert with_root[0].id == "a/one.glb" and with_root[0].up == "z" and with_root[0].allow_untextured
    mesh = load_scene(refs[1])
    assert mesh.id == "c/three.obj" and mesh.content_hash == refs[1].content_hash


def test_procedural_spec(tmp_path):
    refs = resolve_scenes(["procedural:3:5"])
    assert [r.seed for r in refs] == [5, 6, 7] and refs[0].id == "procedural-v2:1:5"  # the latest generator
    assert [r.content_hash for r in refs] == [procedural_hash_v2(s) for s in (5, 6, 7)]
    assert [r.seed for r in resolve_scenes(["procedural:2"])] == [0, 1]
    assert resolve_scenes([refs[1].id])[0] == refs[1]  # an id is a spec for that one scene
    m = load_scene(refs[0])
    assert m.id == "procedural-v2:1:5" and m.content_hash == procedural_hash_v2(5) and m.num_faces > 1000
    for bad in ("procedural:", "procedural:x", "procedural:0", "procedural:2:-1", "procedural:1:2:3"):
        with pytest.raises(SceneError, match="procedural"):
            resolve_scenes([bad])


def test_hm3d_and_mp3d_layouts(tmp_path):
    hm = tmp_path / "hm3d"
    for split, sid in (("val", "TEEsavR23oF"), ("val", "Bxsab7TdCmq"), ("train", "AaBbCc")):
        d = hm / split / f"0080{len(sid) % 10}-{sid}"
        d.mkdir(parents=True)
        write_glb(d / f"{sid}.glb")
    (hm / "val" / "README").mkdir()
    val = resolve_scenes([f"hm3d:{hm}:val"])
    assert [r.id for r in val] == sorted(r.id for r in val) and len(val) == 2
    assert all(r.id.startswith("val/") and r.split_hint == "val" and r.up == "y" for r in val)
    assert {r.split_hint for r in resolve_scenes([f"hm3d:{hm}"])} == {"val", "train"}
    with pytest.raises(SceneError, match="no split folder"):
        resolve_scenes([f"hm3d:{hm}:test"])

    mp = tmp_path / "mp3d"
    for sid in ("17DRP5sb8fy", "2azQ1b91cZZ"):
        (mp / sid).mkdir(parents=True)
        write_glb(mp / sid / f"{sid}.glb")
    allref = resolve_scenes([f"mp3d:{mp}"])
    assert [r.id for r in allref] == ["17DRP5sb8fy/17DRP5sb8fy.glb", "2azQ1b91cZZ/2azQ1b91cZZ.glb"]
    assert all(r.up == "z" for r in allref)
    lst = tmp_path / "list.txt"
    lst.write_text("2azQ1b91cZZ\n")
    assert [r.id for r in resolve_scenes([f"mp3d:{mp}:{lst}"])] == ["2azQ1b91cZZ/2azQ1b91cZZ.glb"]
    lst.write_text("nope\n")
    with pytest.raises(SceneError, match="nope"):
        resolve_scenes([f"mp3d:{mp}:{lst}"])
    m = load_scene(allref[0])  # Z-up: the quads' +y extent becomes -z
    assert m.vertices[:, 2].min() == pytest.approx(-1.0, abs=0.51)


def test_bad_specs(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "x.txt").write_text("x")
    for spec, match in ((str(tmp_path / "missing.glb"), "no such file"), (str(tmp_path / "empty"), "no mesh files"),
                        (str(tmp_path / "*.glb"), "glob matches no"), (str(tmp_path / "x.txt"), "unsupported"),
                        (f"hm3d:{tmp_path / 'none'}", "not a folder")):
        with pytest.raises(SceneError, match=match):
            resolve_scenes([spec])
    with pytest.raises(SceneError):
        resolve_scenes([])


def test_find_scene_checks_presence_and_hash(tmp_path):
    (tmp_path / "sub").mkdir()
    p = write_glb(tmp_path / "sub" / "s.glb")
    ref = resolve_scenes([str(tmp_path)])[0]
    found = find_scene(ref.id, ref.content_hash, tmp_path)
    assert found.path.resolve() == p.resolve() and found.content_hash == ref.content_hash
    with pytest.raises(SceneError, match="content hash differs"):
        find_scene(ref.id, "0" * 64, tmp_path)
    with pytest.raises(SceneError, match="not found"):
        find_scene("sub/other.glb", ref.content_hash, tmp_path)
    assert find_scene("procedural:1:4", procedural_hash(4), None).seed == 4
    with pytest.raises(SceneError, match="content hash differs"):
        find_scene("procedural:1:4", procedural_hash(5), None)
    p.write_bytes(p.read_bytes() + b"\0" * 4)
    with pytest.raises(SceneError, match="changed"):
        load_scene(ref)


# --- the shared scenes ------------------------------------------------------------


@pytest.mark.shared
@pytest.mark.parametrize("name, min_textures, min_textured_frac", [
    ("aws_small_house_nodoors.glb", 40, 0.95),  # 84 references to 44 images; 3 parts lack theirs
    ("rendu_fireplace_room.glb", 14, 0.85),
    ("aws_hospital_partial.glb", 25, 0.95),
])
def test_shared_scenes_load_with_textures(scenes_dir, name, min_textures, min_textured_frac):
    m = load_mesh(scenes_dir / name)
    assert 100_000 <= m.num_faces <= 160_000
    assert len(m.textures) >= min_textures
    assert m.num_textured_faces / m.num_faces >= min_textured_frac
    assert all(t.ndim == 3 and t.shape[2] == 3 and t.dtype == np.uint8 for t in m.textures)
    assert np.mean([t.std() for t in m.textures]) > 10  # real pictures, not grey
    used = np.unique(m.face_texture[m.face_texture >= 0])
    assert len(used) == len(m.textures)
    lo, hi = m.bounds
    assert lo[1] > -3.5 and hi[1] < 6.5  # Y-up, metres
