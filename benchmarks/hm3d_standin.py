"""An HM3D-sized scene, simulated: load time, resident memory of one generation worker,
frames and episodes per second, and the memory 32 workers would need.

No HM3D scan can be had here, so a stand-in with HM3D's statistics is built at run time
and written as a .glb with trimesh to a temporary folder: a two-storey procedural
apartment (v2, stairs between the floors) whose faces are subdivided into triangles of
about equal area, about ``--triangles`` in all (HM3D: about 1 M), textured by ``--textures``
JPEG atlases of ``--texture-size`` squared (HM3D: about 60 of 2048 x 2048), one atlas per
region of a floor, box-mapped at 1 texel a millimetre or so, as a scan's atlases cover
regions of the house.

Each measurement runs in a fresh process (``--measure``), which is what one generation
worker is: imports, then ``pixnav_data.generate.run_shard`` (one shard of ``--episodes``
episodes as a worker of ``pixnav-gen`` makes it: the scene load -- glTF parse, texture
decode, navmesh, ray-casting BVH, shading tables -- and the episodes); then, on the scene
it loaded, single-pose renders beside the same poses in the unsubdivided apartment (the
baseline, in the same process); last a second, timed load for the split of the load time.
Memory is the worker's resident set from /proc/self/status after its shard (VmRSS; VmHWM
its peak; RssAnon the private part, RssFile the libraries' pages), not the Python heap.
32 workers need 32 x the peak at most; spawned workers share only the libraries' pages,
so 32 x (peak - RssFile) + RssFile is the closer figure. Times are wall (the machine may
be loaded) and CPU seconds of this one-thread process.

When one worker peaks above 2 GB, the script runs the same worker again with textures
decoded at 1 / ``--reduce`` of their size (libjpeg's scaled decoding through
``cv2.IMREAD_REDUCED_COLOR_K``, patched into the loader for this process only: a what-if,
the shipped loader is unchanged) and says what that cut buys.

    OMP_NUM_THREADS=1 python benchmarks/hm3d_standin.py [--triangles 1000000 --textures 60 --quick] [--out FILE]

Sizes are GB = 10^9 and MB = 10^6 bytes (before issue 27 this script printed GiB as "GB").
``--out FILE`` also writes both workers' figures as JSON with the machine line (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: HM3D's statistics the stand-in copies (the issue: about 1 M triangles, 60 textures of 2048^2, two floors)
sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

HM3D_TRIANGLES, HM3D_TEXTURES, HM3D_TEXTURE_SIZE = 1_000_000, 60, 2048
WORKERS = 32
LIMIT_GB = 2.0
#: texels per metre of the box mapping (HM3D's atlases: about a millimetre a texel)
TEXELS_PER_M = 1000.0


# ---------------------------------------------------------------- building the stand-in


def _sub_triangles(n: int) -> np.ndarray:
    """(n^2, 3, 3) barycentric weights of the corners of face (A, B, C)'s n x n subdivision,
    in the face's own winding."""
    out = []
    for i in range(n):
        for j in range(n - i):
            out.append([(i, j), (i + 1, j), (i, j + 1)])
            if i + j <= n - 2:
                out.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
    uv = np.asarray(out, dtype=np.float64) / n  # (n^2, 3, 2): weights of B and C
    return np.concatenate([1.0 - uv.sum(-1, keepdims=True), uv], -1)  # (n^2, 3, 3)


def subdivide(tri: np.ndarray, target: int) -> np.ndarray:
    """(F, 3, 3) triangles -> about ``target`` triangles of about equal area, (F', 3, 3)."""
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=-1)
    lo, hi = 1e-9, float(area.max())
    for _ in range(60):  # bisect the per-triangle area a0: n_f = round(sqrt(area_f / a0))
        a0 = math.sqrt(lo * hi)
        count = int((np.maximum(1, np.rint(np.sqrt(area / a0))) ** 2).sum())
        lo, hi = (a0, hi) if count > target else (lo, a0)
    n = np.maximum(1, np.rint(np.sqrt(area / hi))).astype(int)
    parts = []
    for k in np.unique(n):
        w = _sub_triangles(int(k))  # (k^2, 3, 3)
        parts.append(np.einsum("scj,fjd->fscd", w, tri[n == k]).reshape(-1, 3, 3))
    return np.concatenate(parts)


def texture(rng: np.random.Generator, size: int) -> bytes:
    """One photo-like JPEG atlas, size x size: a colour, soft blotches and fine grain."""
    import cv2

    base = rng.uniform(60, 200, 3)
    soft = cv2.resize(rng.normal(0, 28, (32, 32, 3)).astype(np.float32), (size, size), interpolation=cv2.INTER_CUBIC)
    grain = rng.normal(0, 6, (size, size, 1)).astype(np.float32)
    img = np.clip(base + soft + grain, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


def build_standin(path: Path, triangles: int, n_textures: int, tex_size: int, seed: int = 0) -> dict:
    """Write the stand-in .glb; returns its statistics."""
    import PIL.Image
    import trimesh
    from trimesh.visual.material import PBRMaterial
    from trimesh.visual.texture import TextureVisuals

    from pixnav_data.sim.procgen import procedural

    base = procedural.generate("v2", seed, two_storey=True)
    tri = subdivide(base.triangles.astype(np.float64), triangles)
    centre = tri.mean(1)
    lo, hi = base.bounds
    floors = 2
    per_floor = n_textures // floors
    cols = max(1, round(math.sqrt(per_floor * (hi[0] - lo[0]) / max(hi[2] - lo[2], 1e-6))))
    rows = max(1, math.ceil(per_floor / cols))
    floor = np.clip(((centre[:, 1] - lo[1]) / (hi[1] - lo[1]) * floors).astype(int), 0, floors - 1)
    cx = np.clip(((centre[:, 0] - lo[0]) / (hi[0] - lo[0]) * cols).astype(int), 0, cols - 1)
    cz = np.clip(((centre[:, 2] - lo[2]) / (hi[2] - lo[2]) * rows).astype(int), 0, rows - 1)
    region = (floor * per_floor + np.minimum(cz * cols + cx, per_floor - 1)) % n_textures
    # box mapping: drop the axis of the face normal's largest component
    normal = np.abs(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    drop = normal.argmax(1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[drop]  # (F, 2)
    uv = np.take_along_axis(tri, keep[:, None, :].repeat(3, 1), axis=2) * (TEXELS_PER_M / tex_size)  # (F, 3, 2)
    rng = np.random.default_rng(seed)
    geoms = {}
    for t in range(n_textures):
        sel = region == t
        if not sel.any():
            continue
        f = int(sel.sum())
        image = PIL.Image.open(io.BytesIO(texture(rng, tex_size)))  # JPEG: trimesh keeps it JPEG
        visual = TextureVisuals(uv=uv[sel].reshape(-1, 2), material=PBRMaterial(baseColorTexture=image))
        geoms[f"region_{t}"] = trimesh.Trimesh(vertices=tri[sel].reshape(-1, 3), faces=np.arange(3 * f).reshape(f, 3),
                                               visual=visual, process=False)
    trimesh.Scene(geoms).export(path, file_type="glb")
    return {"triangles": int(len(tri)), "textures": len(geoms), "texture_size": tex_size,
            "bytes": path.stat().st_size, "floors": floors,
            "extent_m": [round(float(v), 1) for v in hi - lo]}


# ---------------------------------------------------------------- one worker, measured


def status() -> dict[str, float]:
    """VmRSS, VmHWM, RssAnon, RssFile of this process in GB = 10^9 bytes (/proc/self/status's kB are KiB)."""
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM", "RssAnon", "RssFile", "RssShmem"):
            out[key] = int(value.split()[0]) * 1024 / 1e9
    return out


def reduced_decoding(k: int) -> None:
    """Patch the mesh loader (this process only) to decode textures at 1 / k of their size."""
    import cv2

    from pixnav_data.sim import meshload

    flag = {2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4, 8: cv2.IMREAD_REDUCED_COLOR_8}[k]
    plain = meshload._decode_image

    def decode(image):
        fp = getattr(image, "fp", None)
        blob = fp.getvalue() if hasattr(fp, "getvalue") else None
        if blob is not None:
            arr = cv2.imdecode(np.frombuffer(blob, np.uint8), flag)
            if arr is not None and arr.ndim == 3:
                return np.ascontiguousarray(arr[:, :, ::-1])
        return plain(image)

    meshload._decode_image = decode


def _render_times(sim, poses, yaws) -> tuple[float, float]:
    """Median (wall, CPU) seconds of one single-pose render over ``poses``."""
    wall, cpu = [], []
    for p, yaw in zip(poses, yaws):
        t0, c0 = time.perf_counter(), time.process_time()
        sim.render_poses(p[None], [yaw], [0.0])
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def _malloc_trim() -> bool:
    """Hand freed heap memory back to the kernel (glibc), so RSS shows what is still in use."""
    import ctypes

    try:
        return bool(ctypes.CDLL("libc.so.6").malloc_trim(0))
    except (OSError, AttributeError):
        return False


def measure(glb: Path, episodes: int, frames: int, reduce: int, views: Path | None) -> dict:
    """One generation worker on the stand-in, in this (fresh) process: first the shard, as
    ``pixnav-gen``'s worker makes it (its one scene load included), so the peak is a worker's;
    then, on the scene it loaded, single-pose renders beside the unsubdivided apartment; last,
    a second timed load for the split of the load time."""
    from pixnav_data import generate as gen
    from pixnav_data.sim.procgen import procedural
    from pixnav_data.sim.config import SimConfig
    from pixnav_data.sim.scenes import load_scene, resolve_scenes
    from pixnav_data.sim.simulator import Simulator

    from pixnav_core.executor import return_freed_memory

    if reduce > 1:
        reduced_decoding(reduce)
    cfg = SimConfig()
    # as a spawned pixnav-gen worker does in its initializer (executor._init_worker)
    res = {"imported": status(), "returns_freed_memory": return_freed_memory()}
    ref = resolve_scenes([str(glb)])[0]
    with tempfile.TemporaryDirectory() as tmp:
        settings = gen.GenSettings(episodes=episodes, episodes_per_shard=episodes)
        quotas = {d: episodes // len(settings.difficulties) for d in settings.difficulties}
        (Path(tmp) / "shards").mkdir()
        c0 = time.process_time()
        out = gen.run_shard(gen.ShardPlan(index=0, ref=ref, quotas=quotas), settings, cfg, tmp, threads=1)
        res["shard_cpu_s"] = time.process_time() - c0
    res["shard_s"], res["shard_load_s"] = out.seconds, out.load_seconds
    res["episodes"], res["frames"], res["attempts"] = (out.info.episodes, sum(e.length for e in out.info.entries),
                                                       out.attempts)
    res["worker"] = status()
    sim = gen.scene_context(ref, cfg, 1).sim  # the scene run_shard loaded (kept per process)
    res["texture_gb"] = sum(t.nbytes for t in sim.mesh.textures) / 1e9
    res["texture_shape"] = list(sim.mesh.textures[0].shape) if sim.mesh.textures else None
    rng = np.random.default_rng(0)
    poses = []
    for i in range(frames):
        sim.reset(seed=i)
        poses.append(sim.agent_state.position)
    yaws = rng.uniform(-math.pi, math.pi, frames)
    res["render_s"], res["render_cpu_s"] = _render_times(sim, poses, yaws)
    if views is not None:  # the same views, for the parent to compare across texture sizes
        np.save(views, sim.render_poses(np.stack(poses), yaws, np.zeros(frames))[0])
    # baseline in this process: the same apartment unsubdivided, with its own small textures, the
    # same poses (the subdivided surfaces are the apartment's own)
    base = Simulator(procedural.generate("v2", 0, two_storey=True), cfg, n_threads=1)
    res["base_triangles"] = base.mesh.num_faces
    res["base_render_s"], res["base_render_cpu_s"] = _render_times(base, poses, yaws)
    del base
    res["trimmed"] = status() if _malloc_trim() else None  # freed heap handed back: what the scene holds
    t0, c0 = time.perf_counter(), time.process_time()
    mesh = load_scene(ref)
    res["mesh_s"], res["mesh_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    Simulator(mesh, cfg, n_threads=1)
    res["simulator_s"], res["simulator_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
    return res


def run_worker(glb: Path, episodes: int, frames: int, reduce: int, views: Path) -> dict:
    cmd = [sys.executable, __file__, "--measure", str(glb), "--episodes", str(episodes), "--frames", str(frames),
           "--reduce", str(reduce), "--views", str(views)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def report(name: str, r: dict) -> None:
    load_s, load_cpu = r["mesh_s"] + r["simulator_s"], r["mesh_cpu_s"] + r["simulator_cpu_s"]
    w = r["worker"]
    peak, files = w["VmHWM"], w["RssFile"]
    gen_s = r["shard_s"] - r["shard_load_s"]
    print(f"\n{name}: textures {r['texture_gb']:.2f} GB decoded (each {r['texture_shape']})")
    print(f"  scene load {r['shard_load_s']:.1f} s in the worker; timed again: {load_s:.1f} s wall, "
          f"{load_cpu:.1f} s CPU, "
          f"of which mesh and textures {r['mesh_s']:.1f} s ({r['mesh_cpu_s']:.1f} CPU), navmesh + BVH + shading "
          f"tables {r['simulator_s']:.1f} s ({r['simulator_cpu_s']:.1f} CPU)")
    trimmed = (f"; {r['trimmed']['VmRSS']:.2f} after malloc_trim (freed heap handed back)" if r["trimmed"] else "")
    print(f"  resident memory of the worker (GB): {r['imported']['VmRSS']:.2f} after imports, {w['VmRSS']:.2f} after "
          f"its shard, peak (VmHWM) {peak:.2f}: RssAnon {w['RssAnon']:.2f} private, RssFile {files:.2f} "
          f"libraries{trimmed}")
    print(f"  rendering, one 120 x 160 RGB-D pose a call, one thread (medians): {1 / r['render_s']:.0f} frames/s wall, "
          f"{1 / r['render_cpu_s']:.0f} per CPU second; {r['render_cpu_s'] / r['base_render_cpu_s']:.2f} x the CPU "
          f"time of the same apartment at {r['base_triangles']:,} triangles, same poses")
    print(f"  generation (run_shard, one thread): {r['episodes']} episodes, {r['frames']} frames, {r['attempts']} "
          f"attempts in {gen_s:.1f} s after its load: {r['episodes'] / gen_s:.2f} episodes/s, "
          f"{r['frames'] / gen_s:.0f} frames/s wall ({r['shard_cpu_s']:.1f} s CPU with the load)")
    print(f"  {WORKERS} workers: {WORKERS * peak:.1f} GB at {WORKERS} x the peak; about "
          f"{WORKERS * (peak - files) + files:.1f} GB counting the libraries' pages once; one worker "
          f"{'OVER' if peak > LIMIT_GB else 'within'} {LIMIT_GB:g} GB")


def compare_views(a: Path, b: Path) -> str:
    x, y = np.load(a).astype(np.int16), np.load(b).astype(np.int16)
    d = np.abs(x - y)
    mse = float((d.astype(np.float64) ** 2).mean())
    psnr = 10 * math.log10(255.0**2 / mse) if mse else float("inf")
    return (f"views of the same {len(x)} poses: mean |RGB difference| {d.mean():.2f} levels, "
            f"{100 * (d.max(-1) > 16).mean():.1f} % of pixels off by more than 16, PSNR {psnr:.1f} dB")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--triangles", type=int, default=HM3D_TRIANGLES, help=f"(default {HM3D_TRIANGLES})")
    ap.add_argument("--textures", type=int, default=HM3D_TEXTURES, help=f"(default {HM3D_TEXTURES})")
    ap.add_argument("--texture-size", type=int, default=HM3D_TEXTURE_SIZE, help=f"(default {HM3D_TEXTURE_SIZE})")
    ap.add_argument("--episodes", type=int, default=6,
                    help="episodes of the worker's shard, a multiple of 3 (default 6)")
    ap.add_argument("--frames", type=int, default=60, help="single-pose renders timed (default 60)")
    ap.add_argument("--reduce", type=int, default=4, choices=(1, 2, 4, 8),
                    help="what-if texture decoding at 1/K of the size, run when one worker is over 2 GB (default 4)")
    ap.add_argument("--keep", type=Path, default=None, help="write the stand-in here and keep it")
    ap.add_argument("--quick", action="store_true", help="smoke test: 60k triangles, 4 textures of 512, 3 episodes")
    ap.add_argument("--measure", type=Path, default=None, help=argparse.SUPPRESS)  # the worker process
    ap.add_argument("--views", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = ap.parse_args(argv)
    rec = Recorder(args.out)
    if args.measure is not None:
        print(json.dumps(measure(args.measure, args.episodes, args.frames, args.reduce, args.views)))
        return 0
    if args.quick:
        args.triangles, args.textures, args.texture_size, args.episodes, args.frames = 60_000, 4, 512, 3, 10
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        glb = folder / "hm3d-standin.glb"
        t0 = time.perf_counter()
        stats = build_standin(glb, args.triangles, args.textures, args.texture_size)
        print(f"stand-in: {stats['triangles']:,} triangles, {stats['textures']} JPEG textures of "
              f"{args.texture_size} x {args.texture_size}, {stats['floors']} floors (stairs between), "
              f"{stats['extent_m']} m, {stats['bytes'] / 1e6:.0f} MB .glb, "
              f"built in {time.perf_counter() - t0:.0f} s; "
              f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
        full = run_worker(glb, args.episodes, args.frames, 1, Path(tmp) / "full.npy")
        report("one generation worker, textures as stored", full)
        figures = {"standin": stats, "full": full, "cut": None, "workers": WORKERS}
        if full["worker"]["VmHWM"] > LIMIT_GB or args.quick:
            cut = run_worker(glb, args.episodes, args.frames, args.reduce, Path(tmp) / "cut.npy")
            report(f"what-if: textures decoded at 1/{args.reduce} (libjpeg scaled decoding)", cut)
            figures["cut"] = cut
            load = {k: v["mesh_cpu_s"] + v["simulator_cpu_s"] for k, v in (("full", full), ("cut", cut))}
            print(f"\n  the cut: peak {full['worker']['VmHWM']:.2f} -> {cut['worker']['VmHWM']:.2f} GB per worker, "
                  f"render CPU time {cut['render_cpu_s'] / full['render_cpu_s']:.2f} x, scene load CPU time "
                  f"{load['cut'] / load['full']:.2f} x")
            print(f"  {compare_views(Path(tmp) / 'full.npy', Path(tmp) / 'cut.npy')}")
    rec.write(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
