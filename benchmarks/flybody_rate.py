"""Single-core stepping rate of flybody's flight RL environment (reference point).

Measures how many simulated seconds per wall-clock second the TuragaLab/flybody
flight-imitation environment (`flybody.fly_envs.flight_imitation()`: MuJoCo fly
model, wing-beat pattern generator, synthetic constant-speed reference; no
data downloads) advances on this machine, stepping with zero (or random)
actions and resetting whenever an episode ends. Prints ONE JSON line.

Not part of guf; run it with a separate venv's python, pinned to one core:
    python3.11 -m venv /work/scratch/flybody_venv
    /work/scratch/flybody_venv/bin/pip install "numpy==1.26.4" dm_control h5py mediapy
    # flybody source (github TuragaLab/flybody @d015e9b) extracted to /work/scratch/flybody_src
    /work/scratch/flybody_venv/bin/pip install --no-deps -e /work/scratch/flybody_src
    taskset -c 1 /work/scratch/flybody_venv/bin/python benchmarks/flybody_rate.py --seconds 20
If the checkout lacks some visual meshes (a snapshot without its large blobs),
`--placeholder-meshes` writes ellipsoid stand-ins for the missing .obj files
(visual-only, contype 0: they change head/thorax inertia, not the step cost);
add it once on the first run if the script says meshes are missing.
Also times bare mujoco.mj_step on the env's compiled model (no Python task
overhead) for --bare-seconds. Exit 2 if flybody is unimportable or meshes miss.
"""
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "MUJOCO_NUM_THREADS"):
    os.environ[_v] = "1"
os.environ.setdefault("MUJOCO_GL", "disable")  # no rendering needed; avoids GLFW/X11 probing
import argparse, json, re, subprocess, sys, time  # noqa: E402

# Missing-mesh stand-ins: sphere centre (mesh units) and radius per file, placed on the
# collision ellipsoids; head/fly masses come out within ~1% of flybody test_flybare values.
_PLACEHOLDERS = {"thorax_body.obj": ((-0.096, 0, 1.204), 0.47), "thorax_black.obj": ((-0.096, 0, 1.204), 0.05),
                 "head_body.obj": ((-0.793, 0, 1.171), 0.33), "head_red.obj": ((-0.793, 0, 1.171), 0.20),
                 "head_ocelli.obj": ((-0.793, 0, 1.171), 0.03), "head_black.obj": ((-0.793, 0, 1.171), 0.05)}


def _sphere_obj(c, r, n=10):  # vertices only: MuJoCo builds the convex hull (faces) itself
    import numpy as np
    t, p = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, 2 * n, endpoint=False))
    v = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3) * r + c
    return "# guf flybody_rate.py placeholder mesh\n" + "".join("v %.5f %.5f %.5f\n" % tuple(x) for x in np.unique(v.round(6), axis=0))


def _check_meshes(assets, make):
    xml = open(os.path.join(assets, "fruitfly.xml")).read()
    missing = [f for f in re.findall(r'file="([^"]+\.obj)"', xml) if not os.path.exists(os.path.join(assets, f))]
    for f in missing:
        if not make or f not in _PLACEHOLDERS:
            print(f"flybody_rate: mesh {f} missing in {assets}; rerun with --placeholder-meshes", file=sys.stderr)
            sys.exit(2)
        open(os.path.join(assets, f), "w").write(_sphere_obj(*_PLACEHOLDERS[f]))
    return [f for f in _PLACEHOLDERS if os.path.exists(os.path.join(assets, f))
            and open(os.path.join(assets, f)).readline().startswith("# guf flybody_rate.py")]


def _commit(pkg_dir):
    root = os.path.dirname(pkg_dir)
    f = os.path.join(root, "FLYBODY_COMMIT")  # written by hand for a checkout without .git
    if os.environ.get("FLYBODY_COMMIT") or os.path.exists(f):
        return os.environ.get("FLYBODY_COMMIT") or open(f).read().strip()
    return subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip() or None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="wall time to step for")
    ap.add_argument("--random", action="store_true", help="uniform random actions instead of zeros")
    ap.add_argument("--bare-seconds", type=float, default=3.0, help="wall time for the bare mj_step timing")
    ap.add_argument("--placeholder-meshes", action="store_true", help="write stand-ins for missing .obj meshes")
    a = ap.parse_args()
    try:
        import flybody
        from flybody import fly_envs
    except Exception as e:  # noqa: BLE001
        print(f"flybody_rate: flybody not importable ({type(e).__name__}: {e}); see module docstring", file=sys.stderr)
        sys.exit(2)
    import numpy as np, mujoco
    from importlib.metadata import version
    pkg = os.path.dirname(flybody.__file__)
    placeholder = _check_meshes(os.path.join(pkg, "fruitfly", "assets"), a.placeholder_meshes)
    rng = np.random.RandomState(0)
    env = fly_envs.flight_imitation(random_state=np.random.RandomState(0))
    spec = env.action_spec()
    act = lambda: rng.uniform(spec.minimum, spec.maximum).astype(spec.dtype) if a.random else np.zeros(spec.shape, spec.dtype)
    env.reset()
    for _ in range(20):
        env.reset() if env.step(act()).last() else None
    dt_c, dt_p = env.control_timestep(), env.physics.timestep()
    steps = resets = 0; reset_wall = 0.0  # noqa: E702
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < a.seconds:
        ts = env.step(act())
        steps += 1
        if ts.last():
            r0 = time.perf_counter()
            env.reset()
            reset_wall += time.perf_counter() - r0
            resets += 1
    wall = time.perf_counter() - t0
    m, d, n, t1 = env.physics.model.ptr, env.physics.data.ptr, 0, time.perf_counter()
    while time.perf_counter() - t1 < a.bare_seconds:
        mujoco.mj_step(m, d)
        n += 1
    bare = n * dt_p / (time.perf_counter() - t1)
    notes = (f"{'random' if a.random else 'zero'} actions; {resets} episode resets (episodes end at the end of the 200-step "
             f"synthetic reference or on termination), reset wall {reset_wall:.2f}s included in wall_s; "
             f"step-only sim_s/wall_s {steps * dt_c / max(wall - reset_wall, 1e-9):.4f}; "
             f"{round(dt_c / dt_p)} physics substeps per control step; bare mj_step sim_s/wall_s {bare:.4f}; cpu affinity {sorted(os.sched_getaffinity(0))}")
    if placeholder:
        notes += f"; PLACEHOLDER meshes (visual-only, ellipsoid stand-ins): {','.join(placeholder)}"
    print(json.dumps({"env": "flybody.fly_envs.flight_imitation(random_state=np.random.RandomState(0))",
                      "control_timestep_s": dt_c, "physics_timestep_s": dt_p, "steps": steps, "wall_s": round(wall, 3),
                      "sim_s_per_wall_s": round(steps * dt_c / wall, 5), "env_steps_per_s": round(steps / wall, 2),
                      "mujoco": mujoco.__version__, "dm_control": version("dm_control"),
                      "flybody_commit": _commit(pkg), "notes": notes}))


if __name__ == "__main__":
    main()
