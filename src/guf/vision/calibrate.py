"""Vision calibration: matched filters, response fits and the paper's Figs. 5-7.

``calibrate(out)`` builds m_x and m_z from the stereotyped motions, sweeps
forward (0-0.5 m/s) and vertical (+-0.1 m/s, at 0 and 0.25 m/s forward) speeds
in the corridor with the head level (the paper's assumption, so the trimmed
body pitch does not enter), fits eq. 18 for each axis, fits the linear
estimator beside it, and writes:

    m_x.npz, m_z.npz         the filters with their provenance
    calibration.json         the fits, the sweeps, both estimators' errors
    fig5.png fig6.png fig7.png

The closed loop reuses the filters and fits (:func:`load`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np

from guf._version import __version__
from guf.io import atomic_write_json
from guf.plots import figure, save, styled
from guf.vision.emd import EMDArray, EMDParams, grating_response_closed_form
from guf.vision.eye import Eye
from guf.vision.filters import (MatchedFilter, Motion, VelocityFit, corridor_for_vision, fit_response,
                                noise_weighted_estimator, paper_filters, record)
from guf.vision.render import Renderer

HEIGHT_MM = 60.0
#: the calibration's recordings (mm/ms): the forward sweep's speeds, the vertical sweep's climb rates and the
#: forward speeds they are flown at, and the vertical recordings' averaging window (ms)
FORWARD_SPEEDS = np.linspace(0.0, 0.5, 21)
VERTICAL_SPEEDS = np.linspace(-0.1, 0.1, 9)
CLIMB_FORWARD_SPEEDS = (0.0, 0.25)
CLIMB_AVERAGE_MS = 300.0
OPERATING_POINT = 0.25


def pair_response(wavelength, spacing, speed, h=1.0, c=0.4, tau=35.0, blur=0.0, periods=6):
    """Mean response of one simulated pair to a drifting grating (for Fig. 5); angles in rad."""
    k = 2 * np.pi / wavelength
    amp = c * math.exp(-(np.pi**2) * blur**2 / (4 * math.log(2) * wavelength**2))
    w = k * abs(speed)
    T = 2 * np.pi / w
    n_settle = int(12 * tau / h)
    n_avg = int(round(periods * T / h))
    e = EMDArray(np.array([[0, 1]]), h, EMDParams(tau=tau))
    xs = np.array([spacing, 0.0])
    acc = []
    for i in range(n_settle + n_avg + 1):
        r = e.step(0.5 + amp * np.sin(k * (xs - speed * i * h)))[0]
        if i >= n_settle:
            acc.append(r)
    return float(np.trapezoid(np.array(acc), dx=h) / (n_avg * h))


def calibrate(out: Path, eye: Eye | None = None, emd: EMDParams = EMDParams(), average_ms: float = 600.0,
              scene=None, figures: bool = True, render_method: str = "auto", progress: bool = True) -> dict:
    """Calibrate in ``scene`` (default: the closed loop's corridor, :func:`~guf.vision.filters.corridor_for_vision`), rendering
    by ``render_method`` (the closed loop's, so that its filters see the receptor values they were fitted on).
    ``progress``: a progress bar on stderr over the recordings (and figures), which
    :func:`guf.progress.quiet` silences. ``figures``: True draws fig5-7 as PNG, False none, or the file
    formats to draw them in (e.g. ("png", "pdf", "svg") or "png,pdf,svg"; guf.io.figure_format_list)."""
    from guf.progress import bar as progress_bar

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    eye = eye or Eye.icosphere()
    vx, vz, v_fwds = FORWARD_SPEEDS, VERTICAL_SPEEDS, CLIMB_FORWARD_SPEEDS
    steps = 2 + vx.size + len(v_fwds) * vz.size + (3 if figures else 0)
    with progress_bar(steps, desc="vision calibration", unit="step", enabled=progress, delay=0.5,
                      dynamic_ncols=True) as bar:
        res = _calibrate(out, eye, emd, average_ms, scene, figures, render_method, vx, vz, v_fwds, bar)
    atomic_write_json(out / "calibration.json", res)  # last: its presence marks a complete calibration
    return res


def _calibrate(out, eye, emd, average_ms, scene, figures, render_method, vx, vz, v_fwds, bar) -> dict:
    """:func:`calibrate`'s work, advancing ``bar`` (a tqdm bar) once per recording and figure; the
    calibration.json dict (not yet written)."""
    bar.set_postfix_str("matched filters m_x, m_z")
    mx, mz = paper_filters(eye, height_mm=HEIGHT_MM, emd=emd)
    bar.update(2)
    mx.save(out / "m_x.npz")
    mz.save(out / "m_z.npz")
    sc = scene if scene is not None else corridor_for_vision()
    ren = Renderer.of(eye, sc, method=render_method)
    runs = []
    for v in vx:
        bar.set_postfix_str(f"forward {v:.3f} m/s")
        runs.append(record(eye, sc, forward_motion(v, average_ms), emd=emd, renderer=ren, keep_series=True))
        bar.update(1)
    eps_x = np.array([r[0] for r in runs])
    fx = mx.output(eps_x)
    fit_x = fit_response(vx, fx, operating_point=OPERATING_POINT)
    est_x, sat_x = fit_x.estimate(fx)
    fz = {}
    eps_z = {}
    for v_fwd in v_fwds:
        rows = []
        for v in vz:
            bar.set_postfix_str(f"vertical {v:+.3f} m/s at {v_fwd:g} m/s forward")
            rows.append(record(eye, sc, climb_motion(v_fwd, v), emd=emd, renderer=ren)[0])
            bar.update(1)
        eps_z[v_fwd] = np.array(rows)
        fz[v_fwd] = mz.output(eps_z[v_fwd])
    fit_z = fit_response(vz, fz[0.0], odd=True)
    est_z = {k: fit_z.estimate(v)[0] for k, v in fz.items()}
    # Franz & Krapp's noise-weighted linear estimator on the same runs (forward: the monotonic branch)
    sel = vx <= fit_x.v_max + 1e-9
    w_x = noise_weighted_estimator([r[1] for r in runs], vx, v_max=0.15)
    lin_x = eps_x @ w_x
    # instantaneous estimates (one EMD frame, no averaging): their spread is what the noise weighting reduces
    k_op = int(np.argmin(np.abs(vx - OPERATING_POINT)))
    inst_lin = runs[k_op][1] @ w_x
    inst_paper = fit_x.estimate(runs[k_op][1] @ mx.m)[0]
    near = (vx >= 0.2) & (vx <= 0.3)
    close = np.abs(vx - OPERATING_POINT) <= 0.025 + 1e-9
    res = {
        "guf_version": __version__,
        "eye": eye.name, "n_receptors": eye.n_receptors, "n_detectors": int(eye.pairs.shape[0]),
        "emd": asdict(emd), "height_mm": HEIGHT_MM, "corridor": sc.name,
        "fit_x": fit_x.to_dict(), "fit_z": fit_z.to_dict(),
        "forward_sweep": {"speed_m_s": vx.tolist(), "filter_output": fx.tolist(), "estimate_m_s": est_x.tolist(),
                          "saturated": sat_x.astype(int).tolist(), "linear_estimate_m_s": lin_x.tolist()},
        "vertical_sweep": {"speed_m_s": vz.tolist(),
                           **{f"forward_{k:g}": {"filter_output": fz[k].tolist(), "estimate_m_s": est_z[k].tolist()}
                              for k in fz}},
        "max_error_near_operating_point_m_s": float(np.max(np.abs(est_x[near] - vx[near]))),
        "max_error_within_0_025_of_operating_point_m_s": float(np.max(np.abs(est_x[close] - vx[close]))),
        "linear_estimator_max_error_on_branch_m_s": float(np.max(np.abs(lin_x[sel] - vx[sel]))),
        "instantaneous_sd_at_operating_point_m_s": {"paper_matched_filter": float(np.std(inst_paper)),
                                                    "noise_weighted_linear": float(np.std(inst_lin))},
        "paper_estimator_max_error_on_branch_m_s": float(np.max(np.abs(est_x[sel] - vx[sel]))),
        "vertical_change_with_forward_speed_m_s": float(np.max(np.abs(est_z[0.25] - est_z[0.0]))),
    }
    np.save(out / "w_linear_x.npy", w_x)
    if figures:
        bar.set_postfix_str("figures")
        fmts = None if figures is True else figures  # True: png, as always; else the formats asked for
        _fig5(out / "fig5.png", eye, formats=fmts)
        bar.update(1)
        _fig6(out / "fig6.png", eye, mx, formats=fmts)
        bar.update(1)
        _fig7(out / "fig7.png", vx, est_x, sat_x, lin_x, vz, est_z, formats=fmts)
        bar.update(1)
    return res


def calibration_key(eye: Eye, scene, emd: EMDParams, render_method: str = "auto") -> str:
    """Identity of a calibration: a hash of the eye (directions, pairs, acceptance), the scene's arrays,
    the EMD parameters, the height, the renderer's method tags (ring, stripe, soft rule and tables) and
    the render method when it is not the default."""
    import hashlib

    from guf.vision.render import METHOD_TAG, SOFT_TAG, TABLE_TAG

    h = hashlib.sha256()
    for a in (eye.directions_E, eye.pairs):
        h.update(np.ascontiguousarray(a).tobytes())
    if hasattr(scene, "arrays"):
        a = scene.arrays()
        for x in (a.kind, a.geom, a.mean, a.comp_start, a.comp):
            h.update(np.ascontiguousarray(x).tobytes())
        background = float(a.background)
    else:  # a world (guf.vision.world.spec.World): its compiled arrays, every one
        w = scene.compile()
        for x in w.kernel_args():
            h.update(np.ascontiguousarray(x).tobytes())
        background = ["world", w.luminance_range]
    h.update(json.dumps([eye.acceptance_deg, background, asdict(emd), HEIGHT_MM,
                         METHOD_TAG, TABLE_TAG, SOFT_TAG]
                        + ([] if render_method == "auto" else [render_method]), default=str).encode())
    return h.hexdigest()[:16]


def forward_motion(v_mm_ms: float, average_ms: float = 600.0) -> Motion:
    """A recording of the forward sweep: along x through (0, 0, HEIGHT_MM) at v_mm_ms."""
    return Motion((0.0, 0.0, HEIGHT_MM), (v_mm_ms, 0.0, 0.0), average_ms=average_ms)


def climb_motion(v_fwd_mm_ms: float, v_mm_ms: float) -> Motion:
    """A recording of the vertical sweep: climbing at v_mm_ms while flying forward at v_fwd_mm_ms (a shorter
    window keeps the eye between 15 and 105 mm above the floor)."""
    return Motion((0.0, 0.0, HEIGHT_MM), (v_fwd_mm_ms, 0.0, v_mm_ms), average_ms=CLIMB_AVERAGE_MS)


def calibration_path_mm(average_ms: float = 600.0, every: int = 10) -> np.ndarray:
    """Eye positions (n, 3) mm the calibration's recordings fly (every ``every``-th frame of each, and its last):
    the forward sweep and the climbs and sinks, so a world can be checked before it is calibrated in."""
    motions = [forward_motion(v, average_ms) for v in FORWARD_SPEEDS]
    motions += [climb_motion(vf, v) for vf in CLIMB_FORWARD_SPEEDS for v in VERTICAL_SPEEDS]
    pts = []
    for m in motions:
        _, _, P = m.frames()
        pts.append(P[np.unique(np.r_[np.arange(0, len(P), every), len(P) - 1])])
    return np.unique(np.vstack(pts).round(9), axis=0)


#: The manifest of a cached calibration folder: a cache entry (:func:`guf.io.write_entry`) keyed by the
#: calibration key, whose payload is JSON {file name: sha256 of its bytes} of every file in the folder.
MANIFEST = "manifest.entry"


def write_manifest(folder, key: str) -> None:
    """Write ``folder``'s :data:`MANIFEST` (every file's checksum, under ``key``), atomically and last."""
    from guf.io import digest, write_entry

    folder = Path(folder)
    files = {f.name: digest(f.read_bytes()) for f in sorted(folder.iterdir()) if f.is_file() and f.name != MANIFEST}
    write_entry(folder / MANIFEST, key, json.dumps(files, sort_keys=True).encode())


def check_manifest(folder, key: str) -> str | None:
    """None when the calibration folder is whole and ``key``'s (its manifest names every file with its
    checksum), else what is wrong (one line). ``guf.io.DamagedEntry`` never escapes."""
    from guf.io import DamagedEntry, digest, read_entry

    folder = Path(folder)
    try:
        payload = read_entry(folder / MANIFEST, key)
        if payload is None:
            return "no manifest (partial, or from an older guf)"
        files = json.loads(payload)
        if not isinstance(files, dict) or "calibration.json" not in files:
            return "its manifest lists no calibration"
    except (DamagedEntry, ValueError) as e:
        return f"manifest: {e}"
    for name, want in files.items():
        try:
            got = digest((folder / name).read_bytes())
        except OSError:
            return f"{name} is missing or unreadable"
        if got != want:
            return f"{name} does not match its checksum (changed, cut short or garbled)"
    return None


def cached(eye: Eye | None = None, scene=None, emd: EMDParams = EMDParams(), render_method: str = "auto",
           progress: bool = True):
    """The calibration of (eye, scene, EMDs, render method), computed once and kept in $GUF_CACHE_DIR:
    (m_x, m_z, fit_x, fit_z, forward sweep dict). The folder carries a :data:`MANIFEST` (its key and every
    file's checksum); a folder that is partial, damaged or another key's is calibrated again and replaced
    whole (one ``guf.io.CacheWarning``). ``progress``: the calibration's progress bar when it runs (minutes;
    :func:`guf.progress.quiet` silences it)."""
    import os
    import shutil
    import uuid

    from guf.io import cache_dir, warn_rebuilt

    eye = eye or Eye.icosphere()
    scene = scene if scene is not None else corridor_for_vision()
    key = calibration_key(eye, scene, emd, render_method)
    folder = cache_dir() / f"vision_calibration_{key}"

    def whole():
        """The loaded calibration if the folder is whole, else what is wrong with it (a str)."""
        problem = check_manifest(folder, key)
        if problem is None:
            try:
                mx, mz, fit_x, fit_z = load(folder)
                return mx, mz, fit_x, fit_z, json.loads((folder / "calibration.json").read_text())["forward_sweep"]
            except Exception as e:  # noqa: BLE001 - a checksummed file that does not load: rebuild it
                problem = f"does not load: {type(e).__name__}"
        return problem

    got = whole() if folder.exists() else "missing"
    if not isinstance(got, str):
        return got
    if got != "missing":
        warn_rebuilt(folder, got)
    # calibrate beside it and move it into place by renames: concurrent workers never read half a folder
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp = folder.with_name(f".{folder.name}.{tag}.tmp")
    old = folder.with_name(f".{folder.name}.{tag}.old")
    try:
        calibrate(tmp, eye=eye, emd=emd, scene=scene, figures=False, render_method=render_method,
                  progress=progress)
        write_manifest(tmp, key)
        if folder.exists() and isinstance(whole(), str):
            try:  # still damaged: move it aside (another process may just have replaced it)
                os.rename(folder, old)
            except OSError:
                pass
        try:
            os.rename(tmp, folder)
        except OSError:  # another process got there first: its calibration is the same
            if isinstance(whole(), str):
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    got = whole()
    if isinstance(got, str):
        raise RuntimeError(f"vision calibration {folder} is damaged right after it was written ({got})")
    return got


def load(folder) -> tuple[MatchedFilter, MatchedFilter, VelocityFit, VelocityFit]:
    """The filters and fits written by :func:`calibrate`."""
    folder = Path(folder)
    mx = MatchedFilter.load(folder / "m_x.npz")
    mz = MatchedFilter.load(folder / "m_z.npz")
    c = json.loads((folder / "calibration.json").read_text())

    def vf(d):
        return VelocityFit(d["a"], d["b"], d["v_max_m_s"], d["odd"], d["f_max"])

    return mx, mz, vf(c["fit_x"]), vf(c["fit_z"])


@styled
def _fig5(path, eye, formats=None):
    """The paper's Fig. 5: an HR-EMD pair's mean response to drifting gratings against temporal frequency,
    guf's EMD beside the closed form."""
    dphi = math.radians(float(np.mean(eye.neighbour_angles_deg())))
    blur = math.radians(eye.acceptance_deg)
    fig, ax = figure(1, 1, width=4.8, height=3.2)
    a = ax[0, 0]
    tf = np.logspace(-0.5, 1.6, 14)  # temporal frequency, Hz
    tt = np.logspace(-0.5, 1.6, 200)
    for lam_deg, col in ((20.0, "C0"), (40.0, "C1")):
        lam = math.radians(lam_deg)
        sim = [pair_response(lam, dphi, f * 1e-3 * lam, blur=blur) for f in tf]
        cf = grating_response_closed_form(0.4, lam, dphi, tt * 1e-3 * lam, blur=blur)
        a.semilogx(tt, cf, "-", color=col, label=f"closed form, λ = {lam_deg:g}°")
        a.semilogx(tf, sim, "o", ms=3, color=col, label=f"guf EMD, λ = {lam_deg:g}°")
    a.axvline(1e3 / (2 * math.pi * 35.0), color="grey", ls=":", lw=0.8)
    a.set_xlabel("temporal frequency v/λ (Hz)")
    a.set_ylabel("mean EMD response")
    a.set_title(f"HR-EMD, τ = 35 ms, Δφ = {math.degrees(dphi):.2f}°, Δρ = {eye.acceptance_deg:g}°")
    a.legend(fontsize=7)
    save(fig, path, formats)


@styled
def _fig6(path, eye, mx, formats=None):
    """The paper's Fig. 6: the forward-speed matched filter m_x on the sphere, seen from the front and from
    behind (orthographic views along -x and +x); each detector pair an arrow along its preferred direction,
    its length its weight. Laid out by matplotlib's constrained layout, so the titles are never clipped."""
    d = eye.directions_E
    P = eye.pairs
    w = mx.m / np.max(np.abs(mx.m))
    fig, ax = figure(1, 2, width=7.5, height=4.2, layout="constrained")
    for a, sgn, title in ((ax[0, 0], 1.0, "front hemisphere (looking forward)"),
                          (ax[0, 1], -1.0, "rear hemisphere (looking backward)")):
        A, B = d[P[:, 0]], d[P[:, 1]]
        mid = 0.5 * (A + B)
        keep = sgn * mid[:, 0] > 0
        # orthographic view along +-x: horizontal = -y (right) for the front, +y for the rear; vertical = z
        hx = -sgn * mid[keep, 1]
        hz = mid[keep, 2]
        dvec = (A - B)[keep]
        dvec /= np.linalg.norm(dvec, axis=1, keepdims=True)
        u = -sgn * dvec[:, 1] * w[keep]
        v = dvec[:, 2] * w[keep]
        a.quiver(hx, hz, u, v, angles="xy", scale_units="xy", scale=12.0, width=0.004, color="k")
        a.add_patch(__import__("matplotlib.patches", fromlist=["Circle"]).Circle((0, 0), 1.0, fill=False, lw=0.6))
        a.set_aspect("equal")
        a.set_xlim(-1.1, 1.1)
        a.set_ylim(-1.1, 1.1)
        a.set_title(title)
        a.set_axis_off()  # a view of the sphere: no axes, ticks or spines
        a.text(0.0, -1.08, "floor", ha="center", va="top", fontsize=7, color="0.4")
        a.text(0.0, 1.08, "sky", ha="center", va="bottom", fontsize=7, color="0.4")
    fig.suptitle("matched filter $m_x$ (forward speed): each detector pair's weight, drawn along the pair's axis")
    save(fig, path, formats)


@styled
def _fig7(path, vx, est_x, sat_x, lin_x, vz, est_z, formats=None):
    """The paper's Fig. 7: the forward and vertical speed estimates against the true speeds (m/s)."""
    fig, ax = figure(1, 2, width=7.5, height=3.3)
    a = ax[0, 0]
    a.plot([0, 0.5], [0, 0.5], "k:", lw=0.8, label="truth")
    ok = ~sat_x
    a.plot(vx[ok], est_x[ok], "s", mfc="none", ms=5, label="matched filter, eq. 18")
    a.plot(vx[~ok], est_x[~ok], "x", ms=5, color="C3", label="saturated (flagged)")
    a.plot(vx, lin_x, ".", ms=4, color="C2", label="noise-weighted linear (Franz & Krapp)")
    a.axvline(OPERATING_POINT, color="grey", lw=0.6, ls="--")
    a.set_xlabel("true forward speed (m/s)")
    a.set_ylabel("estimate (m/s)")
    a.legend(fontsize=7)
    b = ax[0, 1]
    b.plot([-0.1, 0.1], [-0.1, 0.1], "k:", lw=0.8)
    for k, m in (("0", "s"), ("0.25", "o")):
        b.plot(vz, est_z[float(k)], m, mfc="none", ms=5, label=f"forward {k} m/s")
    b.set_xlabel("true vertical speed (m/s)")
    b.set_ylabel("estimate (m/s)")
    b.legend(fontsize=7)
    save(fig, path, formats)
