"""Ray engines for the worlds' meshes (issue 17): guf's numba BVH (guf.vision.world.bvh) against Embree
(the ``embreex`` binding from PyPI), on speed, agreement and install weight, one core.

Scenes: a closed room (a 400 x 400 x 100 mm box whose six faces are grids of triangles, the floor displaced
by up to 15 mm of bumps) of about 10 000, 100 000 and 1 000 000 triangles. Frames as a compound eye's: a
batch of rays (642 receptors x 9 = 5778, and 20 000) from one origin in fixed random directions, the origin
moving along a flight path through the room, one batch per frame; batch "5778s" is the 5778 sorted in elevation
bands and azimuth (neighbouring rays in a row, as an eye's receptors: coherent rays). Engines:

* numba loop: one compiled loop over all the frames calling mesh_hit per ray (as the renderer will: no
  Python per frame);
* numba batch: cast_mesh_rays called from Python once per frame;
* Embree batch: EmbreeScene.run(origins, dirs, output=1) (float32, Embree's robust mode, embreex's serial
  rtcIntersect1 loop) called from Python once per frame, the origins array filled in Python.

Also: the build times, the per-call overhead (one ray per call), the agreement of hit triangles and t between
the engines, the threads Embree starts (TBB, for its build), the Embree part again pinned to one CPU
(``taskset -c 0``, in a subprocess), and the install weight (wheel sizes from ``pip download --no-deps``,
installed sizes from the distributions' RECORD files). Prints a table and one JSON record, and writes
benchmarks/ray_engines.json. Without embreex the Embree part is skipped with a message.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_ray_engines.py
    NUMBA_NUM_THREADS=1 python benchmarks/bench_ray_engines.py --quick     # 10 000 triangles only
    python benchmarks/bench_ray_engines.py --no-download                     # no pip download (sizes)
"""

import importlib.metadata as md
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from guf.vision.world.bvh import build_bvh, cast_mesh_rays, mesh_hit  # noqa: E402

HERE = Path(__file__).parent
#: cells per side of each of the room's six faces: 12 n^2 triangles
ROOM_CELLS = {"10k": 29, "100k": 91, "1M": 289}
#: ray batches: label -> (rays per frame, directions ordered): random directions in random order, and (the
#: "s" batch) the same ordered in elevation bands and azimuth, as an eye's receptors are (coherent rays)
BATCHES = {"5778": (5778, False), "20000": (20_000, False), "5778s": (5778, True)}
#: seconds of frames per timing (best of REPEATS)
BUDGET_S = 0.4
REPEATS = 5


# --------------------------------------------------------------------------
# the scenes
# --------------------------------------------------------------------------
def _grid(n, corner, eu, ev):
    """2 n^2 triangles (., 9) mm of the parallelogram corner + [0, 1] eu + [0, 1] ev."""
    i = np.arange(n + 1) / n
    P = corner + i[:, None, None] * eu + i[None, :, None] * ev
    a, b, c, d = P[:-1, :-1], P[1:, :-1], P[1:, 1:], P[:-1, 1:]
    return np.vstack([np.concatenate([a, b, c], axis=-1).reshape(-1, 9),
                      np.concatenate([a, c, d], axis=-1).reshape(-1, 9)])


def room(n, half=200.0, height=100.0, bump=15.0):
    """The closed room of 12 n^2 triangles (T, 9) mm: |x|, |y| <= half, 0 <= z <= height, each face an n x n
    grid, the floor raised by bumps (zero at its rim, so the room stays closed)."""
    x, y, z = np.eye(3)
    c0, c1 = np.array([-half, -half, 0.0]), np.array([-half, half, 0.0])
    faces = [_grid(n, c0, 2 * half * x, 2 * half * y), _grid(n, c0 + height * z, 2 * half * x, 2 * half * y),
             _grid(n, c0, 2 * half * x, height * z), _grid(n, c1, 2 * half * x, height * z),
             _grid(n, c0, 2 * half * y, height * z), _grid(n, c0 + 2 * half * x, 2 * half * y, height * z)]
    tv = np.vstack(faces).reshape(-1, 3, 3)
    X, Y = tv[..., 0] / half, tv[..., 1] / half
    h = bump * np.cos(np.pi * X / 2) ** 2 * np.cos(np.pi * Y / 2) ** 2 * (0.6 + 0.4 * np.sin(7 * X) * np.cos(5 * Y))
    tv[..., 2] = np.where(tv[..., 2] == 0.0, h, tv[..., 2])
    return tv.reshape(-1, 9)


def flight(n_frames, rng):
    """Eye positions (n_frames, 3) mm along a wavy path through the room."""
    s = np.linspace(0.0, 1.0, n_frames)
    path = np.c_[-150 + 300 * s, 60 * np.sin(2 * np.pi * s), 35 + 20 * np.sin(6 * np.pi * s)]
    return path + rng.normal(0, 0.1, (n_frames, 3))


def band_order(d, n_bands=40):
    """A sort key (n,) of directions d (n, 3): elevation bands, azimuth alternately up and down each band."""
    band = np.floor((np.arcsin(np.clip(d[:, 2], -1, 1)) + np.pi / 2) / np.pi * n_bands)
    a = (np.arctan2(d[:, 1], d[:, 0]) + np.pi) / (2 * np.pi)
    return band + np.where(band % 2 == 0, a, 1 - a) * 0.999


def directions(n, rng):
    """n random unit vectors (n, 3)."""
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


# --------------------------------------------------------------------------
# the engines
# --------------------------------------------------------------------------
@njit
def numba_frames(P, D, node_start, tri_start, bvh_box, bvh_meta, tri_v, out_t, out_tri):
    """Every frame's rays (origin P[f] (3,) mm, directions D (R, 3)) by mesh_hit in one compiled loop; the
    last frame's hits into out_t, out_tri (R,). Returns the sum of t over the hits (a checksum)."""
    acc = 0.0
    for f in range(P.shape[0]):
        for r in range(D.shape[0]):
            t, i, _, _ = mesh_hit(P[f, 0], P[f, 1], P[f, 2], D[r, 0], D[r, 1], D[r, 2], np.inf, node_start,
                                  tri_start, bvh_box, bvh_meta, tri_v)
            out_t[r] = t
            out_tri[r] = i
            if i >= 0:
                acc += t
    return acc


def numba_batch_frames(P, D, box, meta, tv):
    """cast_mesh_rays from Python once per frame; the last frame's (t, tri)."""
    O = np.empty_like(D)
    for f in range(P.shape[0]):
        O[:] = P[f]
        t, tri = cast_mesh_rays(O, D, 0, 0, box, meta, tv)
    return t, tri


def embree_scene(tv):
    """An Embree scene of the triangles tv (T, 9) (float32), committed (the first run commits)."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(tv.reshape(-1, 3, 3), dtype=np.float32))
    scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), output=1)
    return scene


def embree_frames(scene, P, D32):
    """scene.run from Python once per frame; the last frame's (t, tri) (float64, int64; inf / -1 for none)."""
    O = np.empty_like(D32)
    for f in range(P.shape[0]):
        O[:] = P[f]
        res = scene.run(O, D32, output=1)
    tri = res["primID"].astype(np.int64)
    return np.where(tri >= 0, res["tfar"].astype(np.float64), np.inf), tri


def time_frames(fn, P, rng_frames=None):
    """Best seconds per frame of fn(P_sub) over REPEATS runs of as many frames as fill BUDGET_S."""
    t0 = time.perf_counter()
    fn(P[:3])
    per = (time.perf_counter() - t0) / 3
    n = int(min(P.shape[0], max(10, BUDGET_S / max(per, 1e-9))))
    best = np.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn(P[:n])
        best = min(best, time.perf_counter() - t0)
    return best / n, n


def call_overhead(fn, n=2000):
    """Seconds per call of fn() (a one-ray batch: the fixed cost of a call from Python)."""
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def threads():
    """The number of threads of this process."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("Threads:"):
            return int(line.split()[1])
    return -1


def have_embree():
    """True if embreex imports."""
    try:
        import embreex  # noqa: F401
        return True
    except ImportError:
        return False


# --------------------------------------------------------------------------
# measurements
# --------------------------------------------------------------------------
def scene_data(name, seed=0):
    """(triangles in leaf order (T, 9), bvh_box, bvh_meta, numba build s, frames' origins, {R: dirs})."""
    rng = np.random.default_rng(seed)
    tv = room(ROOM_CELLS[name])
    t0 = time.perf_counter()
    box, meta, order = build_bvh(tv)
    build_s = time.perf_counter() - t0
    P = flight(20_000, rng)
    D = {}
    for label, (R, ordered) in BATCHES.items():
        d = directions(R, rng)
        D[label] = d[np.argsort(band_order(d))] if ordered else d
    return np.ascontiguousarray(tv[order]), box, meta, build_s, P, D


def measure_embree(names):
    """Embree's build time, frames and call overhead for the scenes: {name: {...}} (and threads)."""
    out = {"threads_before": threads()}
    for name in names:
        tv, box, meta, _, P, D = scene_data(name)
        t0 = time.perf_counter()
        scene = embree_scene(tv)
        rec = {"build_s": time.perf_counter() - t0, "threads_after_build": threads()}
        for R in BATCHES:
            D32 = D[R].astype(np.float32)
            s, n = time_frames(lambda Pf: embree_frames(scene, Pf, D32), P)
            rec[f"R{R}"] = {"s_per_frame": s, "frames_timed": n}
        o1, d1 = np.zeros((1, 3), np.float32), D["5778"][:1].astype(np.float32)
        rec["call_overhead_s"] = call_overhead(lambda: scene.run(o1, d1, output=1))
        out[name] = rec
        del scene
    out["threads_end"] = threads()
    return out


def agreement(t_a, tri_a, t_b, tri_b):
    """Fractions of rays with the same triangle, the same hit/miss, and max |dt| (mm) where both hit."""
    both = (tri_a >= 0) & (tri_b >= 0)
    dt = np.abs(t_a[both] - t_b[both])
    same = tri_a == tri_b
    return {"same_triangle": float(same.mean()), "same_hit_or_miss": float(np.mean((tri_a >= 0) == (tri_b >= 0))),
            "max_abs_dt_mm": float(dt.max()) if dt.size else 0.0,
            "max_abs_dt_mm_same_triangle": float(np.abs(t_a - t_b)[same & both].max()) if np.any(same & both) else 0.0,
            "n_rays": int(t_a.size)}


def install_weight(download=True):
    """Wheel sizes (pip download --no-deps of the installed versions, MB) and installed sizes (the files a
    distribution's RECORD lists, MB) of embreex, numba and llvmlite."""
    out = {}
    for dist in ("embreex", "numba", "llvmlite"):
        try:
            d = md.distribution(dist)
        except md.PackageNotFoundError:
            continue
        size = 0
        for f in d.files or ():
            p = Path(d.locate_file(f))
            if p.is_file():
                size += p.stat().st_size
        out[dist] = {"version": d.version, "installed_mb": size / 1e6}
        # du -sk of the distribution's top-level folders in site-packages (its package, its .libs, ...)
        tops = sorted({Path(d.locate_file(f.parts[0])) for f in d.files or () if len(f.parts) > 1
                       and not f.parts[0].endswith(".dist-info") and f.parts[0] != ".."})
        if tops and shutil.which("du"):
            p = subprocess.run(["du", "-sk", *map(str, tops)], capture_output=True, text=True)
            if p.returncode == 0:
                out[dist]["du_mb"] = sum(int(line.split()[0]) for line in p.stdout.splitlines()) * 1024 / 1e6
                out[dist]["du_dirs"] = [t.name for t in tops]
    if download:
        tmp = tempfile.mkdtemp(prefix="guf_wheels_")
        try:
            for dist, rec in out.items():
                sub = Path(tmp) / dist
                p = subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "-q", "-d", str(sub),
                                    f"{dist}=={rec['version']}"], capture_output=True, text=True)
                wheels = list(sub.glob("*.whl")) if p.returncode == 0 else []
                if wheels:
                    rec["wheel"] = wheels[0].name
                    rec["wheel_mb"] = wheels[0].stat().st_size / 1e6
                else:
                    rec["wheel_error"] = (p.stderr.strip().splitlines() or ["no wheel"])[-1]
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def main(names, download=True):
    rec = {"benchmark": "ray_engines", "command": " ".join(["NUMBA_NUM_THREADS=" + os.environ["NUMBA_NUM_THREADS"],
                                                              "python"] + sys.argv),
           "machine": {"processor": platform.processor(), "cpu_model": _cpu_model(), "cpu_count": os.cpu_count(),
                       "affinity": sorted(os.sched_getaffinity(0)), "platform": platform.platform()},
           "versions": {"python": platform.python_version(), "numpy": np.__version__,
                        **{k: v["version"] for k, v in install_weight(download=False).items()}},
           "threads": {k: os.environ[k] for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS")},
           "batches": {k: {"rays": v[0], "ordered": v[1]} for k, v in BATCHES.items()}, "scenes": {}}
    embree = have_embree()
    if not embree:
        print("embreex is not installed: the Embree part is skipped (pip install embreex to measure it)")
    # compile once on a small mesh
    tv, box, meta, _, P, D = scene_data("10k")
    out_t, out_tri = np.empty(8), np.empty(8, np.int64)
    numba_frames(P[:1], D["5778"][:8], 0, 0, box, meta, tv, out_t, out_tri)
    cast_mesh_rays(P[:8], D["5778"][:8], 0, 0, box, meta, tv)
    for name in names:
        tv, box, meta, build_s, P, D = scene_data(name)
        sc = {"triangles": int(tv.shape[0]), "bvh_nodes": int(box.shape[0]), "numba_build_s": build_s}
        scene = embree_scene(tv) if embree else None
        for R in BATCHES:
            Dr = D[R]
            out_t, out_tri = np.empty(Dr.shape[0]), np.empty(Dr.shape[0], np.int64)
            s_loop, n_loop = time_frames(lambda Pf: numba_frames(Pf, Dr, 0, 0, box, meta, tv, out_t, out_tri), P)
            s_batch, n_batch = time_frames(lambda Pf: numba_batch_frames(Pf, Dr, box, meta, tv), P)
            sc[f"R{R}"] = {"numba_loop": {"s_per_frame": s_loop, "frames_timed": n_loop},
                           "numba_batch": {"s_per_frame": s_batch, "frames_timed": n_batch}}
            if embree:
                # agreement on a few frames' rays
                agree = []
                for f in (0, 5000, 10000, 15000):
                    tn, trn = numba_batch_frames(P[f:f + 1], Dr, box, meta, tv)
                    te, tre = embree_frames(scene, P[f:f + 1], Dr.astype(np.float32))
                    agree.append((tn, trn, te, tre))
                sc[f"R{R}"]["agreement"] = agreement(*(np.concatenate(a) for a in zip(*agree)))
        del scene
        o1, d1 = P[:1].copy(), D["5778"][:1].copy()
        sc["numba_batch_call_overhead_s"] = call_overhead(lambda: cast_mesh_rays(o1, d1, 0, 0, box, meta, tv))
        rec["scenes"][name] = sc
        print(f"  {name}: {tv.shape[0]} triangles measured", file=sys.stderr, flush=True)
    if embree:
        rec["embree"] = measure_embree(names)
        rec["embree_pinned_cpu0"] = _pinned(names)
    rec["install"] = install_weight(download)
    _rates(rec, names, embree)
    print_table(rec, names, embree)
    (HERE / "ray_engines.json").write_text(json.dumps(rec, indent=2))
    print(json.dumps(rec))
    return rec


def _rates(rec, names, embree):
    """Adds rays/s and frames/s beside every s_per_frame."""
    def add(d, R):
        d["frames_per_s"] = 1.0 / d["s_per_frame"]
        d["rays_per_s"] = BATCHES[R][0] / d["s_per_frame"]
    for name in names:
        for R in BATCHES:
            for eng in ("numba_loop", "numba_batch"):
                add(rec["scenes"][name][f"R{R}"][eng], R)
            if embree:
                for key in ("embree", "embree_pinned_cpu0"):
                    if name in rec.get(key, {}):
                        add(rec[key][name][f"R{R}"], R)


def _pinned(names):
    """measure_embree in a subprocess pinned to CPU 0 by taskset (None if taskset is missing)."""
    if shutil.which("taskset") is None:
        return None
    p = subprocess.run(["taskset", "-c", "0", sys.executable, __file__, "--embree-only", *names],
                       capture_output=True, text=True, env=dict(os.environ))
    if p.returncode != 0:
        print(p.stderr, file=sys.stderr)
        return {"error": p.stderr.strip().splitlines()[-1:]}
    return json.loads(p.stdout[p.stdout.index("{"):])


def _cpu_model():
    """The CPU's model name from /proc/cpuinfo ('' if none)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def print_table(rec, names, embree):
    """The table of rays/s and frames/s per scene, batch and engine, then agreement and install weight."""
    print(f"one core: NUMBA_NUM_THREADS={rec['threads']['NUMBA_NUM_THREADS']}, machine {rec['machine']['cpu_model']}"
          f" x {rec['machine']['cpu_count']}")
    print("(batch 5778s: the 5778 directions ordered as an eye's receptors)")
    print(f"{'scene':>6} {'tris':>8} {'batch':>6} | {'engine':<22} {'Mrays/s':>8} {'frames/s':>9}")
    for name in names:
        sc = rec["scenes"][name]
        for R in BATCHES:
            rows = [("numba loop (compiled)", sc[f"R{R}"]["numba_loop"]),
                    ("numba batch (py/frame)", sc[f"R{R}"]["numba_batch"])]
            if embree:
                rows.append(("embree batch (py/frame)", rec["embree"][name][f"R{R}"]))
                if rec.get("embree_pinned_cpu0") and name in rec["embree_pinned_cpu0"]:
                    rows.append(("embree, taskset -c 0", rec["embree_pinned_cpu0"][name][f"R{R}"]))
            for label, d in rows:
                print(f"{name:>6} {sc['triangles']:>8} {R:>6} | {label:<22} {d['rays_per_s'] / 1e6:>8.2f}"
                      f" {d['frames_per_s']:>9.1f}")
    for name in names:
        sc = rec["scenes"][name]
        line = f"{name}: build numba {sc['numba_build_s']:.3f} s"
        if embree:
            e = rec["embree"][name]
            line += (f", embree {e['build_s']:.3f} s (threads {e['threads_after_build']});"
                     f" per-call overhead numba {sc['numba_batch_call_overhead_s'] * 1e6:.1f} us,"
                     f" embree {e['call_overhead_s'] * 1e6:.1f} us")
            for R in BATCHES:
                a = sc[f"R{R}"]["agreement"]
                line += (f"; R={R}: same tri {a['same_triangle'] * 100:.3f} %, same hit/miss"
                         f" {a['same_hit_or_miss'] * 100:.3f} %, max|dt| {a['max_abs_dt_mm']:.2e} mm")
        print(line)
    for dist, w in rec["install"].items():
        wheel = f"wheel {w['wheel_mb']:.1f} MB" if "wheel_mb" in w else "wheel ?"
        print(f"install: {dist} {w['version']}: {wheel}, installed {w['installed_mb']:.1f} MB (RECORD),"
              f" du {w.get('du_mb', float('nan')):.1f} MB of {', '.join(w.get('du_dirs', []))}")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if "--embree-only" in sys.argv[1:]:
        print(json.dumps(measure_embree(args or list(ROOM_CELLS))))
    else:
        names = ["10k"] if "--quick" in sys.argv[1:] else (args or list(ROOM_CELLS))
        main(names, download="--no-download" not in sys.argv[1:])
