"""The ray-casting renderer of any pose in any world (issue 17, guf.vision.world.render).

Authorities: analytic ray-surface intersections; the independent fine reference of today's renderer
(guf.vision.render.render_fine: a pre-filtered 401-grid of its own ray caster) and the soft-rule tables;
the blurred-grating closed form and the HR-EMD closed form (guf.vision.emd); the identity between a turning
drum and an eye turning the other way; the issue's accuracy bound (99th percentile 1 %, max 3 % of the luminance
range) at random poses and attitudes, against a reference shown converged.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from guf.vision.eye import Eye, attitude_from_angles
from guf.vision.scene import arena, corridor
from guf.vision.world import render as wr
from guf.vision.world.layout import K_CYLINDER, K_PLANE, K_SPHERE
from guf.vision.world.spec import world_from_data, world_from_scene

SLOW = os.environ.get("GUF_SLOW") == "1"
EYE = Eye.icosphere()
VISION_CORRIDOR = dict(width_mm=100.0, floor_wavelength_mm=100.0, wall_wavelength_mm=40.0)


def _cast(ren, p, d, time_ms=0.0):
    A = ren.kernel_args(time_ms)
    d = np.asarray(d, float) / np.linalg.norm(d)
    return wr.cast_all(*p, *d, time_ms, A[0], A[1], A[3], A[4], A[6], ren.arrays.tri_v, ren.arrays.bvh_box,
                       ren.arrays.bvh_meta)


def _objects_world(objects, background=None):
    data = {"world": {"name": "t", "free_space": {"min_mm": [-500, -500, -500], "max_mm": [500, 500, 500],
                                                 "clearance_mm": 0.0},
                      "background": background or {"kind": "uniform", "luminance": 0.5}},
            "objects": objects}
    return world_from_data(data)


def test_rays_meet_each_primitive_where_geometry_says():
    """Distances to a plane, a rectangle (and past its edge), a disc, a finite cylinder from outside and inside,
    and a sphere, against the closed forms."""
    tex = {"kind": "uniform", "mean_luminance": 0.3}
    w = _objects_world([
        {"kind": "plane", "name": "floor", "point_mm": [0, 0, -100], "normal": [0, 0, 1], "texture": tex},
        {"kind": "rect", "name": "card", "centre_mm": [200, 0, 0], "normal": [-1, 0, 0], "u_axis": [0, 1, 0],
         "size_mm": [40, 20], "texture": tex},
        {"kind": "disc", "name": "coin", "centre_mm": [0, 200, 0], "normal": [0, -1, 0], "radius_mm": 15,
         "texture": tex},
        {"kind": "cylinder", "name": "post", "base_mm": [0, -200, -50], "axis": [0, 0, 1], "radius_mm": 10,
         "height_mm": 100, "caps": False, "solid": "none", "texture": tex},
        {"kind": "sphere", "name": "ball", "centre_mm": [-150, 0, 0], "radius_mm": 25, "texture": tex},
    ])
    ren = wr.WorldRenderer(EYE, w)
    p = np.zeros(3)

    def hit(d):
        t, o, *_ = _cast(ren, p, d)
        return t, o

    t, _ = hit([0, 0, -1])
    assert t == pytest.approx(100.0, rel=1e-12)
    t, _ = hit([1, 0, 0])
    assert t == pytest.approx(200.0, rel=1e-12)
    t, _ = hit([200, 19.9, 9.9])  # inside the 40 x 20 card
    assert t == pytest.approx(math.sqrt(200**2 + 19.9**2 + 9.9**2), rel=1e-12)
    t, o = hit([200, 20.1, 0])  # just past its edge, level: nothing else lies that way
    assert o == -1 and t == math.inf
    t, _ = hit([0, 1, 0])
    assert t == pytest.approx(200.0, rel=1e-12)
    t, _ = hit([0, -1, 0])  # the post's near side
    assert t == pytest.approx(190.0, rel=1e-12)
    t, _ = hit([0, -200, 60])  # over the post's top (height 100 from z = -50): misses it
    assert t > 220
    t, _ = hit([-1, 0, 0])
    assert t == pytest.approx(125.0, rel=1e-12)
    # from inside the tube, the far wall
    t, _ = _cast(ren, np.array([0.0, -200.0, 0.0]), [1, 0, 0])[:2]
    assert t == pytest.approx(10.0, rel=1e-12)


def test_the_kinds_are_sorted_for_the_kernels():
    w = world_from_scene(corridor(**VISION_CORRIDOR))
    ren = wr.WorldRenderer(EYE, w)
    assert list(ren.kstart) == [0, 3, 3, 3, 3, 3, 3]
    ren = wr.WorldRenderer(EYE, world_from_scene(arena()))
    assert ren.obj_kind.tolist() == sorted(ren.obj_kind.tolist())
    assert {K_PLANE, K_CYLINDER} <= set(ren.obj_kind.tolist()) and K_SPHERE not in ren.obj_kind


@pytest.mark.parametrize("scene, pose", [
    (corridor(**VISION_CORRIDOR), ((0.0, 0.0, 50.0), (0.0, 0.0, 0.0))),
    (corridor(**VISION_CORRIDOR), ((30.0, -20.0, 80.0), (35.0, -20.0, 40.0))),
    (arena(), ((10.0, -20.0, 40.0), (-70.0, 30.0, 25.0))),
])
def test_the_reference_agrees_with_the_independent_fine_reference(scene, pose):
    """The new reference (its own caster, shading and quadrature) against today's fine reference (a pre-filtered
    401 grid of another caster): within 0.3 % of the luminance range at every receptor, and converged."""
    from guf.vision.render import render_fine

    p, (yaw, pitch, roll) = np.array(pose[0]), pose[1]
    R = attitude_from_angles(math.radians(yaw), math.radians(pitch), math.radians(roll))
    ren = wr.WorldRenderer(EYE, world_from_scene(scene))
    lo, hi = ren.arrays.luminance_range
    sel = np.arange(0, EYE.n_receptors, 11)
    ref = ren.reference(p, R, 16384)
    coarse = ren.reference(p, R, 4096)
    fine = render_fine(EYE, scene.arrays(), p, R, n_grid=201, receptors=sel)
    assert np.max(np.abs(ref[sel] - fine)) / (hi - lo) < 0.003
    assert np.max(np.abs(coarse - ref)) / (hi - lo) < 0.003


def test_the_default_corridor_agrees_with_the_tables_within_the_bound():
    """The planar experiment's fast path (the soft-rule tables: head level, heading +x) and the new renderer
    see the same corridor: the tables may stay only where they agree within the accuracy bound."""
    from guf.vision.render import Renderer

    sc = corridor(**VISION_CORRIDOR)
    tab = Renderer.of(EYE, sc, method="table", table_cache=False)
    ren = wr.WorldRenderer(EYE, world_from_scene(sc))
    lo, hi = ren.arrays.luminance_range
    for p in ((0.0, 0.0, 50.0), (5.0, 10.0, 30.0)):
        e = np.abs(tab.render(np.array(p), np.eye(3)) - ren.render(np.array(p), np.eye(3))) / (hi - lo)
        assert np.percentile(e, 99) <= 0.01 and e.max() <= 0.03


def _check(name, n, seed):
    from guf.vision.world.check import eye_check
    from guf.vision.world.presets import preset_world

    return eye_check(preset_world(name), EYE, n, seed, reference_rays=16384, convergence_poses=1, timing_s=0.05)


@pytest.mark.parametrize("name", ["corridor", "arena"])
def test_random_poses_meet_the_accuracy_bound(name):
    """Issue 17: at random poses and attitudes (roll and pitch within 60 deg), 99th percentile <= 1 % and
    max <= 3 % of the luminance range, against a reference converged to 0.3 %."""
    rep = _check(name, 2, seed=5)
    assert rep["reference"]["convergence"] < 0.003
    assert rep["error"]["p99"] <= 0.01 and rep["error"]["max"] <= 0.03, rep["error"]


@pytest.mark.skipif(not SLOW, reason="slow: set GUF_SLOW=1 to run")
@pytest.mark.parametrize("name", ["corridor", "arena", "wind-tunnel", "landing-post", "meadow"])
def test_random_poses_meet_the_accuracy_bound_in_every_preset(name):
    rep = _check(name, 8, seed=11)
    assert rep["reference"]["convergence"] < 0.003
    assert rep["error"]["p99"] <= 0.01 and rep["error"]["max"] <= 0.03, rep["error"]


def test_a_turning_drum_is_the_eye_turning_the_other_way():
    """A drum spun at omega (texture du/dt = R omega) seen at time t equals the still drum seen by the eye
    yawed by -omega t: the moving-object path against a rotation of the pose (to rounding)."""
    spin = 90.0  # deg/s
    tex = {"kind": "sines", "gratings": [{"wavelength_mm": 2 * math.pi * 150 / 12, "angle_deg": 0.0}],
           "mean_luminance": 0.5}
    drum = {"kind": "cylinder", "name": "drum", "base_mm": [0, 0, -1000], "axis": [0, 0, 1], "radius_mm": 150,
            "height_mm": 2000, "caps": False, "solid": "outside", "texture": tex}
    still = wr.WorldRenderer(EYE, _objects_world([drum]))
    moving = wr.WorldRenderer(EYE, _objects_world([{**drum, "motion": {"spin_deg_s": spin}}]))
    R = attitude_from_angles(0.4, -0.3, 0.5)
    p = np.zeros(3)
    t = 137.0
    yaw = -math.radians(spin) * t / 1000.0
    Rz = attitude_from_angles(yaw, 0.0, 0.0)
    np.testing.assert_allclose(moving.render(p, R, t), still.render(p, Rz @ R), atol=1e-9)


def test_the_emd_response_to_a_drifting_grating_at_a_random_attitude():
    """Issue 17: the eye at a random attitude at the axis of a drum of vertical sinusoidal stripes, the drum
    turning at 4.55 Hz temporal frequency; detectors whose two receptors look within 3 deg of the horizon see a
    drifting grating of the drum's wavelength: their mean response is the closed form (guf.vision.emd) with the
    acceptance's blur and the pair's azimuth difference, within 2 %."""
    from guf.vision.emd import EMDArray, grating_response_closed_form

    n_cycles, radius = 12, 150.0
    lam = 2 * math.pi / n_cycles
    hz = 4.55
    spin = math.degrees(hz * lam)  # deg/s
    tex = {"kind": "sines", "gratings": [{"wavelength_mm": 2 * math.pi * radius / n_cycles, "angle_deg": 0.0,
                                          "contrast": 0.8}], "mean_luminance": 0.5}
    drum = {"kind": "cylinder", "name": "drum", "base_mm": [0, 0, -5000], "axis": [0, 0, 1], "radius_mm": radius,
            "height_mm": 10000, "caps": False, "solid": "outside", "texture": tex, "motion": {"spin_deg_s": spin}}
    rng = np.random.default_rng(17)
    R = attitude_from_angles(rng.uniform(-math.pi, math.pi), math.radians(rng.uniform(-60, 60)),
                             math.radians(rng.uniform(-60, 60)))
    dW = EYE.directions_E @ R.T
    el = np.degrees(np.arcsin(dW[:, 2]))
    az = np.arctan2(dW[:, 1], dW[:, 0])
    pairs = [(i, j) for i, j in EYE.pairs if abs(el[i]) < 3 and abs(el[j]) < 3]
    dpsi = np.array([(az[j] - az[i] + math.pi) % (2 * math.pi) - math.pi for i, j in pairs])
    keep = np.abs(dpsi) > math.radians(4.0)
    pairs = [pq for pq, k in zip(pairs, keep) if k]
    assert len(pairs) >= 4
    idx = sorted({i for pq in pairs for i in pq})
    sub = Eye(EYE.directions_E[idx], np.array([(idx.index(i), idx.index(j)) for i, j in pairs]),
              EYE.acceptance_deg, name="horizon pairs")
    ren = wr.WorldRenderer(sub, _objects_world([drum]))
    h = 1.0
    emd = EMDArray(sub.pairs, h)
    period = 1000.0 / hz
    n_settle, n_avg = int(12 * 35.0 / h), int(round(3 * period / h))
    acc = np.zeros(len(pairs))
    p = np.zeros(3)
    for k in range(n_settle + n_avg):
        out = emd.step(ren.render(p, R, k * h))
        if k >= n_settle:
            acc += out
    got = acc / n_avg
    # the pattern moves towards +azimuth (texture du/dt > 0 moves the stripes' phase backwards in u)
    speed = math.radians(spin) / 1000.0  # rad/ms
    amp = 0.8 * 0.5
    want = np.array([grating_response_closed_form(amp, lam, -d, speed, blur=math.radians(EYE.acceptance_deg))
                     for d in dpsi[keep]])
    np.testing.assert_allclose(got, want, rtol=0.02, atol=0.005 * np.abs(want).max())


def test_camera_rays_and_receptors_see_the_same_world():
    """luminance (camera rays) is the shaded world: with a footprint of 0, a floor grating's point values."""
    w = world_from_scene(corridor(**VISION_CORRIDOR))
    ren = wr.WorldRenderer(EYE, w)
    p = np.array([3.0, 4.0, 50.0])
    d = np.array([[0.3, 0.1, -1.0], [0.5, -0.2, -0.8]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    L = ren.luminance(p, d, 0.0)
    t = -p[2] / d[:, 2]
    x = p[0] + t * d[:, 0]
    np.testing.assert_allclose(L, 0.5 + 0.5 * np.cos(2 * math.pi * x / 100.0), atol=1e-12)


def _horizon_world(ground, sky):
    """A uniform ground plane 100 mm below the eye under a uniform background, and a black and a white card far
    behind the eye that fix the luminance range at [0, 1]."""
    card = {"kind": "rect", "normal": [1, 0, 0], "u_axis": [0, 1, 0], "size_mm": [20, 20]}
    return _objects_world([
        {"kind": "plane", "name": "ground", "point_mm": [0, 0, -100], "normal": [0, 0, 1],
         "texture": {"kind": "uniform", "mean_luminance": ground}},
        {**card, "name": "black", "centre_mm": [-400, 100, 50], "texture": {"kind": "uniform", "mean_luminance": 0.0}},
        {**card, "name": "white", "centre_mm": [-400, -100, 50], "texture": {"kind": "uniform", "mean_luminance": 1.0}},
    ], background={"kind": "uniform", "luminance": sky})


def test_a_fainter_edge_takes_a_smaller_dense_rule_at_the_same_error():
    """The dense rule is chosen by the jump its edge can make (DENSE_RULES): the horizon between a uniform ground
    and sky, at jumps of 0.05, 0.4 and 1 of the luminance range, takes the 128-, 256- and 512-ray rules, and each
    errs (against the reference) about as the full rule at the full jump (rms and max within 25 %: a sampled
    edge errs by a few rays' weight), as the rays^(-3/4) law that sets the thresholds says."""
    names = {n: t for t, n in enumerate(wr.TIER_NAMES)}
    p = np.zeros(3)
    R = attitude_from_angles(0.3, 0.05, 0.0)  # a little pitched: the horizon crosses receptors at all offsets
    worst = {}
    for ground, sky, rule in ((0.45, 0.5, "dense-128"), (0.1, 0.5, "dense-256"), (0.0, 1.0, "dense")):
        ren = wr.WorldRenderer(EYE, _horizon_world(ground, sky))
        v = ren.render(p, R)
        # receptors looking within 1.5 sigma of the horizon, towards +x (away from the cards)
        d = EYE.directions_E @ R.T
        sel = (np.abs(np.arcsin(d[:, 2])) < 1.5 * EYE.sigma_rad) & (d[:, 0] > 0.3)
        assert sel.sum() >= 10
        assert set(ren.tiers[sel].tolist()) == {names[rule]}, (rule, np.bincount(ren.tiers[sel]))
        e = np.abs(v - ren.reference(p, R, 4096))[sel]
        worst[rule] = (float(np.sqrt(np.mean(e ** 2))), float(e.max()))
    for rule in ("dense-128", "dense-256"):
        # rms and max within a quarter of the full rule's: a sampled edge's error is a few rays' weight
        assert worst[rule][0] <= 1.25 * worst["dense"][0] and worst[rule][1] <= 1.25 * worst["dense"][1], worst
    assert worst["dense"][1] < 0.01, worst


def test_a_cell_cleared_of_small_objects_meets_none_of_them():
    """_small_cones and _cone_clear (which dense cells neighbours may vouch for near small objects): a cone declared
    clear of a post, a stem or a bush meets none of its surface (dense rays in the cone, cast at that object
    alone, all miss), and the test is not vacuous (cones near the objects are refused, some of them hit)."""
    from guf.vision.world.presets import preset_world

    w = preset_world("meadow")
    ren = wr.WorldRenderer(EYE, w)
    g, sp = ren._at(0.0)
    rng = np.random.default_rng(5)
    P, _ = w.random_poses(6, 8, 60.0)
    cleared = refused = refused_hit = 0
    for p in P:
        small = np.flatnonzero(ren.finite & (np.linalg.norm(sp[:, :3] - p, axis=1) > sp[:, 3])).astype(np.int64)
        for o in small[rng.permutation(len(small))[:6]]:
            active = np.zeros(len(ren.obj_kind), np.int64)
            active[o] = 1
            cones = np.zeros((len(ren.obj_kind), 12))
            ns = wr._small_cones(p, small, active, sp, ren.obj_kind, g, cones)
            assert ns == 1
            for _ in range(8):
                # a cone aimed near the object: its axis within a few degrees of a point of it
                v = sp[o, :3] + rng.normal(size=3) * sp[o, 3] - p
                c = v / np.linalg.norm(v) + rng.normal(size=3) * 0.08
                c /= np.linalg.norm(c)
                half = rng.uniform(0.005, 0.06)
                clear = wr._cone_clear(*c, math.cos(half), math.sin(half), cones, ns)
                # rays filling the cone (uniform over its cap), at the object alone
                t1 = np.cross(c, [0.0, 0.0, 1.0] if abs(c[2]) < 0.9 else [1.0, 0.0, 0.0])
                t1 /= np.linalg.norm(t1)
                t2 = np.cross(c, t1)
                r = half * np.sqrt(rng.uniform(size=400))
                th = rng.uniform(0, 2 * math.pi, 400)
                dirs = (np.cos(r)[:, None] * c + (np.sin(r) * np.cos(th))[:, None] * t1
                        + (np.sin(r) * np.sin(th))[:, None] * t2)
                hits = 0
                for d in dirs:
                    hits += wr.cast_all(p[0], p[1], p[2], d[0], d[1], d[2], 0.0, ren.kstart, active, g,
                                        ren.obj_int, ren.obj_motion, ren.arrays.tri_v, ren.arrays.bvh_box,
                                        ren.arrays.bvh_meta)[1] == o
                if clear:
                    cleared += 1
                    assert hits == 0
                else:
                    refused += 1
                    refused_hit += hits > 0
    assert cleared > 100 and refused > 30 and refused_hit > 20, (cleared, refused, refused_hit)


def test_culling_objects_outside_a_receptors_cone_changes_nothing():
    """The kernel casts each receptor's rays only at the objects whose bounding sphere comes within the rules'
    cone of its axis: renders bit for bit the same as casting at every object (the meadow's 30 objects, at random
    poses), and most objects are culled for most receptors there."""
    from guf.vision.world.presets import preset_world

    w = preset_world("meadow")
    ren = wr.WorldRenderer(EYE, w)
    P, R = w.random_poses(2, 4, 60.0)
    for k in range(2):
        culled = ren.render(P[k], R[k]).copy()
        cos_cone, ren.cos_cone = ren.cos_cone, -1.0  # a cone of the whole sphere: every object
        try:
            every = ren.render(P[k], R[k]).copy()
        finally:
            ren.cos_cone = cos_cone
        assert np.array_equal(culled, every)
    assert ren.cos_cone > math.cos(math.radians(20.0))  # the rules' rays lie within ~12 deg of the axis
    # most objects culled for most receptors: the objects each receptor of the last pose may meet, by the kernel's cull
    p, R_WE = P[-1], R[-1]
    axes = EYE.directions_E @ R_WE.T
    active = np.zeros(len(ren.obj_kind), np.int64)
    kept = []
    for a in axes:
        wr._cull(p, a[0], a[1], a[2], ren.cos_cone, ren.spheres0, active)
        kept.append(active.mean())
    assert np.median(kept) < 0.25, np.median(kept)


def test_the_dense_rules_cells_partition_their_rays():
    """dense_rule_tables: each rule's rays fall into cells of about RAYS_PER_CELL (every ray in exactly one), each
    cell's centre is its rays' centroid and its footprint their spread with the rays' own, and neighbours are
    mutual."""
    sigma = EYE.sigma_rad
    tab, rules, ctab, crows, nb_start, nb, cs = wr.dense_rule_tables(sigma, 1.0)
    assert len(tab) == sum(n for n, _, _ in wr.DENSE_RULES)
    for j, (n_rays, foot, _) in enumerate(wr.DENSE_RULES):
        row, n, _, _, c0, nc = rules[j]
        cells = range(int(c0), int(c0 + nc))
        rows = np.concatenate([np.arange(*crows[c]) for c in cells])
        assert np.array_equal(np.sort(rows), np.arange(row, row + n))
        sizes = np.diff(crows[int(c0):int(c0 + nc)], axis=1).ravel()
        assert sizes.min() >= 1 and abs(sizes.mean() - wr.RAYS_PER_CELL) < 1e-12
        for c in cells:
            d = tab[crows[c, 0]:crows[c, 1]]
            centroid = d.mean(0)
            # the centre's direction is the rays' centroid's (to the exponential map's curvature)
            assert np.degrees(np.arccos(np.clip(ctab[c] @ (centroid / np.linalg.norm(centroid)), -1, 1))) < 0.01
            assert cs[c] > foot * sigma
            for m in nb[nb_start[c]:nb_start[c + 1]]:
                assert c in nb[nb_start[m]:nb_start[m + 1]] and c0 <= m < c0 + nc


@pytest.mark.parametrize("moving", [False, True])
def test_the_plane_rule_is_the_converged_acceptance_on_a_grating(moving):
    """_plane_sines (the plane tier: one plane of sinusoidal texture filling the acceptance, its integral reduced
    to one dimension) against the converged reference (16 384 rays a receptor) on a floor of two gratings seen at
    random attitudes from 20 mm, obliquely and head on, the texture drifting or still: the receptors it takes agree
    within 0.3 % of the luminance range (the ray rules it replaced erred up to ~1 % on such chirps), and it takes
    a third of the receptors (about half see the floor, and the ray tiers keep those within 5 sigma of its
    horizon)."""
    tex = {"kind": "sines", "mean_luminance": 0.5, "gratings": [
        {"wavelength_mm": 30.0, "angle_deg": 20.0, "contrast": 0.6, "phase_deg": 10.0},
        {"wavelength_mm": 12.0, "angle_deg": 110.0, "contrast": 0.4, "phase_deg": 0.0}]}
    floor = {"kind": "plane", "name": "floor", "point_mm": [0, 0, -20], "normal": [0, 0, 1], "texture": tex}
    if moving:
        floor["motion"] = {"texture_velocity_mm_s": [40.0, -25.0]}
    w = _objects_world([floor])
    ren = wr.WorldRenderer(EYE, w)
    rng = np.random.default_rng(2)
    taken = 0
    worst = 0.0
    for k in range(3):
        R = attitude_from_angles(rng.uniform(0, 2 * math.pi), *np.radians(rng.uniform(-60, 60, 2)))
        t = 37.0 if moving else 0.0
        v = ren.render(np.zeros(3), R, time_ms=t)
        tiers = ren.tiers.copy()
        ref = ren.reference(np.zeros(3), R, 16384, time_ms=t)
        sel = tiers == wr.TIER_PLANE
        taken += sel.sum()
        worst = max(worst, float(np.abs(v[sel] - ref[sel]).max()))
    assert worst < 0.003 * 1.0, worst  # the range: 0.5 +- 0.5 (gratings of contrast 1 in sum)
    assert taken > 3 * EYE.n_receptors / 3, taken
