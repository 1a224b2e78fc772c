"""How well the renderer renders a world: ``guf eye check`` (issue 17).

:func:`eye_check` renders random poses and attitudes of a world (guf.vision.world.spec.World.random_poses:
positions in its free space, heading uniform, roll and pitch within +-max_tilt_deg) with the renderer
(guf.vision.world.render.WorldRenderer) and with the converged reference (every receptor by a Gaussian
sunflower of ``reference_rays`` rays, :meth:`~guf.vision.world.render.WorldRenderer.reference`), and reports
the receptor errors as a
fraction of the world's luminance range (max and 99th percentile over every receptor of every pose), the
reference's own convergence (the largest change from a reference of a quarter of the rays, on the first
poses), the tiers the receptors took, and the renderer's frames/s on one thread after warm-up.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

#: the reference's rays per receptor (its convergence is reported beside the errors)
REFERENCE_RAYS = 16384


def eye_check(world, eye, n_poses: int = 20, seed: int = 0, max_tilt_deg: float = 60.0,
              reference_rays: int = REFERENCE_RAYS, convergence_poses: int = 2, timing_s: float = 2.0,
              progress=None) -> dict:
    """The accuracy and speed report of ``eye`` (guf.vision.eye.Eye) in ``world`` (a World) as a dict (JSON-ready):
    ``error`` (``max``, ``p99``: fractions of the luminance range, and per tier), ``reference`` (rays,
    ``convergence``: the largest |reference(rays / 4) - reference(rays)| over the first ``convergence_poses``
    poses, as a fraction of the range), ``tiers`` (mean receptors per tier per frame), ``frames_per_s`` (one
    thread, after warm-up, over ``timing_s`` seconds of frames at the poses) and the poses themselves.
    ``progress``: a callable taking a short message per pose (e.g. a tqdm bar's update), or None."""
    from guf.vision.world.render import TIER_NAMES, WorldRenderer

    if not (isinstance(n_poses, int) and n_poses >= 1):
        raise ValueError(f"n_poses must be a positive integer, got {n_poses!r}")
    if not (isinstance(reference_rays, int) and reference_rays >= 64):
        raise ValueError(f"reference_rays must be an integer >= 64, got {reference_rays!r}")
    ren = WorldRenderer(eye, world)
    lo, hi = ren.arrays.luminance_range
    span = hi - lo
    if not span > 0:
        raise ValueError(f"world {world.name!r} shows one luminance only ({lo:g}): nothing to compare")
    P, R = world.random_poses(n_poses, seed, max_tilt_deg)
    errs, tiers, conv = [], [], []
    for k in range(n_poses):
        ref = ren.reference(P[k], R[k], reference_rays)
        v = ren.render(P[k], R[k])
        errs.append(np.abs(v - ref) / span)
        tiers.append(ren.tiers.copy())
        if k < convergence_poses:
            coarse = ren.reference(P[k], R[k], reference_rays // 4)
            conv.append(float(np.max(np.abs(coarse - ref)) / span))
        if progress is not None:
            progress(f"pose {k + 1}/{n_poses}")
    E = np.concatenate(errs)
    T = np.concatenate(tiers)
    per_tier = {}
    for t, name in enumerate(TIER_NAMES):
        sel = T == t
        if sel.any():
            per_tier[name] = {"receptors_per_frame": float(sel.sum() / n_poses), "max": float(E[sel].max()),
                              "p99": float(np.percentile(E[sel], 99))}
    fps = frames_per_second(ren, P, R, timing_s)
    worst = int(np.argmax(E))
    return {
        "world": world.name, "eye": eye.name, "n_receptors": int(eye.n_receptors), "poses": int(n_poses),
        "seed": int(seed), "max_tilt_deg": float(max_tilt_deg),
        "luminance_range": [float(lo), float(hi)],
        "error": {"max": float(E.max()), "p99": float(np.percentile(E, 99)), "mean": float(E.mean()),
                  "worst_pose": worst // eye.n_receptors, "worst_receptor": worst % eye.n_receptors,
                  "per_tier": per_tier, "unit": "fraction of the world's luminance range"},
        "reference": {"rays_per_receptor": int(reference_rays), "convergence": float(max(conv)) if conv else None,
                      "convergence_from_rays": int(reference_rays // 4)},
        "frames_per_s": fps, "threads": _threads(),
        "positions_mm": P.round(6).tolist(), "R_WE": R.round(12).tolist(),
    }


def frames_per_second(ren, P, R, timing_s: float = 2.0) -> float:
    """Frames per second of ``ren.render`` over the poses (P (n, 3), R (n, 3, 3)), cycled, after one warm-up
    pass, for at least ``timing_s`` seconds of wall time."""
    out = np.empty(ren.eye.n_receptors)
    for k in range(len(P)):
        ren.render(P[k], R[k], out=out)
    n = 0
    t0 = time.perf_counter()
    while True:
        for k in range(len(P)):
            ren.render(P[k], R[k], out=out)
        n += len(P)
        dt = time.perf_counter() - t0
        if dt >= timing_s:
            return n / dt


def _threads():
    """The numba threads of this process (the renderer's kernels are serial)."""
    return int(os.environ.get("NUMBA_NUM_THREADS", "0")) or None


def summary_line(rep: dict) -> str:
    """One line of an eye_check report."""
    e = rep["error"]
    conv = rep["reference"]["convergence"]
    return (f"world {rep['world']!r}: {rep['poses']} poses, {rep['n_receptors']} receptors: error max "
            f"{100 * e['max']:.2f} %, 99th percentile {100 * e['p99']:.2f} % of the luminance range "
            f"(reference {rep['reference']['rays_per_receptor']} rays"
            + (f", converged to {100 * conv:.2f} %" if conv is not None and math.isfinite(conv) else "")
            + f"); {rep['frames_per_s']:.0f} frames/s")
