"""The renderer against outside authorities: a very finely sampled reference, the closed form of a
blurred grating, the fade to grey of distant texture, and the compiled kernel against numpy."""

import math

import numpy as np
import pytest

from guf.vision.eye import Eye
from guf.vision.render import Renderer, render_fine
from guf.vision.scene import arena, corridor, floor, noise_corridor

EYE = Eye.icosphere()
I3 = np.eye(3)


@pytest.mark.parametrize("method", ["rings", "stripe"])
@pytest.mark.parametrize("scene, p", [(corridor(), (0, 5, 50)), (corridor(ceiling_height_mm=120), (3, -20, 30)),
                                      (arena(), (10, -20, 40)), (noise_corridor(seed=1), (0, 0, 25)),
                                      (arena(stripes="horizontal", ceiling_height_mm=90.0), (20, 10, 30))])
def test_numba_matches_numpy_reference(scene, p, method):
    """Both compiled kernels (ring rule; stripe-exact, guf.vision.render.stripe) against their numpy twins."""
    r = Renderer.of(EYE, scene, method=method)
    R = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    # 1e-12 of the texture's total amplitude (64 noise components sum their last-bit differences)
    scale = max(1.0, max(s.texture.amplitude for s in scene.surfaces))
    assert np.max(np.abs(r.render(p, R) - r.render_reference(p, R))) <= 1e-12 * scale


def _grating_error(n):
    """Max error / amplitude of the equator receptors at the centre of an arena with n vertical cycles
    against the closed form exp(-pi^2 drho^2 / (4 ln2 lambda^2)) cos(n azimuth), lambda = 2 pi / n."""
    eq = np.nonzero(np.abs(EYE.directions_E[:, 2]) < 1e-9)[0]
    assert eq.size >= 20
    drho = math.radians(EYE.acceptance_deg)
    sc = arena(radius_mm=200.0, n_cycles=n, contrast=1.0)
    v = Renderer.of(EYE, sc).render((0, 0, 100.0), I3)[eq]
    az = np.arctan2(EYE.directions_E[eq, 1], EYE.directions_E[eq, 0])
    lam = 2 * math.pi / n
    expect = 0.5 + 0.5 * math.exp(-math.pi**2 * drho**2 / (4 * math.log(2) * lam**2)) * np.cos(n * az)
    return np.max(np.abs(v - expect)) / 0.5


@pytest.mark.parametrize("n", [6, 12, 18, 24, 36])
def test_requirement_half_percent_blurred_grating(n):
    """Issue requirement: the blurred-grating closed form within 0.5 % of the amplitude for lambda = 60, 30,
    20, 15 and 10 deg. The arena's vertical stripes are rendered by the stripe-exact method (the luminance
    depends on azimuth only; measured 1.4e-7 at 10 deg, docs/vision.md)."""
    assert _grating_error(n) <= 0.005


def test_blurred_grating_closed_form_ring_rule():
    """The ring rule alone (plane textures' default) on the same gratings, with its measured tolerances."""
    eq = np.nonzero(np.abs(EYE.directions_E[:, 2]) < 1e-9)[0]
    drho = math.radians(EYE.acceptance_deg)
    from guf.vision.render import RingRule
    for n, tol in ((6, 0.005), (12, 0.005), (18, 0.0075), (24, 0.015)):
        sc = arena(radius_mm=200.0, n_cycles=n, contrast=1.0)
        A = sc.arrays()
        v = RingRule.of(EYE).render(A, np.array([0, 0, 100.0]), I3, np.empty(EYE.n_receptors))[eq]  # no stripe part
        az = np.arctan2(EYE.directions_E[eq, 1], EYE.directions_E[eq, 0])
        lam = 2 * math.pi / n
        expect = 0.5 + 0.5 * math.exp(-math.pi**2 * drho**2 / (4 * math.log(2) * lam**2)) * np.cos(n * az)
        # in units of the amplitude (contrast x mean); 0.5 % down to lambda = 30 deg, measured beyond
        assert np.max(np.abs(v - expect)) / 0.5 <= tol, n


def _floor_case(h_mm, min_depression_deg, every=4, n_grid=401, method="auto"):
    sc = floor(20.0)
    d = EYE.directions_E
    sel = np.nonzero(d[:, 2] < -math.sin(math.radians(min_depression_deg)))[0][::every]
    fine = render_fine(EYE, sc.arrays(), (0, 0, h_mm), I3, sel, n_grid=n_grid)
    v = Renderer.of(EYE, sc, method=method).render((0, 0, h_mm), I3)[sel]
    return np.max(np.abs(v - fine)) / 0.5


def _corridor_case(p, receptors, n_grid=201, method="auto"):
    sc = corridor()
    fine = render_fine(EYE, sc.arrays(), p, I3, receptors, n_grid=n_grid)
    v = Renderer.of(EYE, sc, method=method).render(p, I3)[receptors]
    return np.max(np.abs(v - fine)) / 0.5


def _nearest(*dirs):
    return np.array([int(np.argmax(EYE.directions_E @ (np.array(v) / np.linalg.norm(v)))) for v in dirs])


#: corridor receptors whose acceptance crosses the floor-wall edge (fly at (0, 0, 20): edge 21.8 deg down
#: sideways) and receptors within 7 deg of the floor's horizon along the corridor
EDGE_RECEPTORS = _nearest((-0.24, 0.89, -0.39), (0.0, 0.69, -0.72), (0.31, -0.92, -0.25), (0.52, -0.79, -0.33))
HORIZON_RECEPTORS = _nearest((-0.96, 0.27, 0.0), (-0.96, 0.13, -0.23), (0.99, 0.0, -0.12), (-0.99, 0.0, -0.15))


def test_fine_reference_converges_near_horizon_and_edges():
    """The pre-filtered fine reference is trustworthy where point samples alias: grazing receptors and
    receptors across the floor-wall edge agree between grids of 201 and 401 (and pre-filters of 1.5 and
    3 cells) to 0.2 % / 0.4 % of the amplitude at h = 5 mm (the error is first order in the grid spacing, docs/vision.md)."""
    sc = corridor().arrays()
    d = EYE.directions_E
    grazing = np.nonzero((d[:, 2] < 0) & (d[:, 2] > -0.1))[0][:2]
    edge = np.array([int(np.argmin(np.linalg.norm(d - np.array([0.241, -0.889, -0.389]), axis=1)))])
    sel = np.r_[grazing, edge]
    a = render_fine(EYE, sc, (0, 0, 5.0), I3, sel, n_grid=201)
    b = render_fine(EYE, sc, (0, 0, 5.0), I3, sel, n_grid=401)
    c = render_fine(EYE, sc, (0, 0, 5.0), I3, sel, n_grid=201, prefilter_cells=3.0)
    assert np.max(np.abs(a - b)) / 0.5 <= 2e-3  # first-order in the grid spacing: 401 is within ~0.05 %
    assert np.max(np.abs(a - c)) / 0.5 <= 4e-3  # measured 0.33 % at a grazing receptor (201 grid)


def test_fine_reference_matches_point_sampling_where_resolved():
    """Where the grid resolves the texture (steep view of a coarse grating) the pre-filtered reference
    equals plain point sampling."""
    sc = floor(40.0).arrays()
    sel = np.nonzero(EYE.directions_E[:, 2] < -0.95)[0][:3]
    a = render_fine(EYE, sc, (0, 0, 30.0), I3, sel, n_grid=201)
    b = render_fine(EYE, sc, (0, 0, 30.0), I3, sel, n_grid=201, prefilter_cells=0.0)
    assert np.max(np.abs(a - b)) / 0.5 <= 1e-5


@pytest.mark.parametrize("h_mm, depression_deg, tol", [
    (10.0, 45.0, 0.001), pytest.param(20.0, 45.0, 0.0015, marks=pytest.mark.slow),
    pytest.param(10.0, 20.0, 0.008, marks=pytest.mark.slow), pytest.param(20.0, 20.0, 0.02, marks=pytest.mark.slow),
    pytest.param(50.0, 45.0, 0.018, marks=pytest.mark.slow), pytest.param(200.0, 45.0, 0.008, marks=pytest.mark.slow),
    pytest.param(50.0, 5.0, 0.03, marks=pytest.mark.slow), pytest.param(10.0, 5.0, 0.08, marks=pytest.mark.slow)])
def test_ring_rule_against_finely_sampled_reference(h_mm, depression_deg, tol):
    """The ring rule (the fallback where the tables do not apply, method="rings"): error in units of the
    texture amplitude, receptors looking down by more than depression_deg, with its measured tolerances
    (docs/vision.md). The fast case uses a subset."""
    fast = (h_mm, depression_deg) == (10.0, 45.0)
    assert _floor_case(h_mm, depression_deg, every=8 if fast else 4, n_grid=201 if fast else 401,
                       method="rings") <= tol


def test_requirement_half_percent_oblique_views():
    """Issue requirement (0.5 % of the contrast against the fine reference), default renderer (the floor's
    table of the adaptive soft rule): oblique views of the floor grating from 20 mm, measured 0.03 %."""
    assert _floor_case(20.0, 20.0, every=8, n_grid=201) <= 0.005


def test_requirement_half_percent_floor_wall_edge():
    """Receptors whose acceptance crosses the floor-wall edge, fly at (0, 0, 20) mm: measured 0.02 %
    against the 401 grid (0.06 % against the 201 grid used here, whose own error is first order there)."""
    assert _corridor_case((0, 0, 20), EDGE_RECEPTORS) <= 0.005


def test_requirement_half_percent_horizon():
    """Receptors within 7 deg of the floor's horizon along the corridor: measured 0.04 %."""
    assert _corridor_case((0, 0, 20), HORIZON_RECEPTORS) <= 0.005


#: the worst receptors of the default renderer over the corridor and the closed loop's corridor (from scans
#: of every 2nd or 3rd receptor against the 201 grid; docs/vision.md) with their poses: near the floor, near a
#: wall, at the stripes' vanishing points along the corridor
HARD_CASES = [("corridor", (0, 0, 5), (480, 231, 486, 360, 225)), ("corridor", (0, 40, 10), (480, 21, 490, 633)),
              ("corridor", (0, -48, 30), (612, 21, 335, 279)), ("vision", (0, -45, 100), (21, 375, 279, 546, 621)),
              ("vision", (0, 0, 5), (549, 537, 21, 72)),
              ("vision", (0, 0, 50), (21,))]


@pytest.mark.parametrize("case", [pytest.param(c, marks=() if i == 0 else pytest.mark.slow)
                                  for i, c in enumerate(HARD_CASES)], ids=lambda c: f"{c[0]}{c[1]}")
def test_requirement_half_percent_hard_receptors(case):
    """The requirement where rules fail: 2 mm to 10 mm from a wall, 5 mm above the floor, and looking along
    the corridor at the walls' stripe vanishing point (a fan of stripes that is not grey however far),
    against the 601 grid. Measured <= 0.36 % (docs/vision.md; 0.62 % with the eye 3 mm above the floor,
    outside the stated domain); the ring rule is 2-26 % off at these receptors."""
    from guf.vision.filters import corridor_for_vision

    name, p, receptors = case
    sc = corridor() if name == "corridor" else corridor_for_vision()
    fine = render_fine(EYE, sc.arrays(), p, I3, np.array(receptors), n_grid=601)
    v = Renderer.of(EYE, sc).render(p, I3)[list(receptors)]
    assert np.max(np.abs(v - fine)) / 0.5 <= 0.005


@pytest.mark.parametrize("h_mm, depression_deg, tol", [
    (20.0, 20.0, 0.005), pytest.param(10.0, 20.0, 0.005, marks=pytest.mark.slow),
    pytest.param(50.0, 20.0, 0.005, marks=pytest.mark.slow), pytest.param(200.0, 20.0, 0.005, marks=pytest.mark.slow),
    pytest.param(10.0, 45.0, 0.005, marks=pytest.mark.slow)])
def test_stripe_method_half_percent_one_surface(h_mm, depression_deg, tol):
    """The opt-in stripe-exact method on one surface meets the 0.5 % bound at oblique views
    (measured 0.30 % at h = 20 mm, > 20 deg; 0.13 / 0.16 / 0.013 % at h = 10 / 50 / 200 mm)."""
    assert _floor_case(h_mm, depression_deg, every=8, n_grid=201, method="stripe") <= tol


def test_stripe_method_edges_at_20mm():
    """The stripe method at these floor-wall edge receptors, fly at 20 mm: measured 0.34 %. (Not the
    requirement: over all edge receptors and heights it reaches 1.05 %, docs/vision.md.)"""
    assert _corridor_case((0, 0, 20), EDGE_RECEPTORS, method="stripe") <= 0.005


def test_distant_texture_fades_to_grey():
    sc = floor(20.0)
    v = Renderer.of(EYE, sc).render((0, 0, 500.0), I3)
    d = EYE.directions_E
    down = d[:, 2] < -0.35
    assert np.max(np.abs(v[down] - 0.5)) / 0.5 < 1e-4  # 25 wavelengths up: grey (measured 6e-7)
    near = Renderer.of(EYE, sc).render((0, 0, 20.0), I3)
    assert np.max(np.abs(near[d[:, 2] < -0.9] - 0.5)) / 0.5 > 0.5  # close up the grating is seen
    # along the horizon the floor is grey at any height
    horizon = (d[:, 2] <= 0) & (d[:, 2] > -0.12)  # within 7 deg of the horizon
    assert horizon.sum() > 40
    assert np.max(np.abs(near[horizon] - 0.5)) / 0.5 < 0.005  # measured 0.11 % (the fine reference: 0.10 %)
    rings = Renderer.of(EYE, sc, method="rings").render((0, 0, 20.0), I3)
    assert np.max(np.abs(rings[horizon] - 0.5)) / 0.5 < 0.04  # the ring rule: measured 3.2 % (docs/vision.md)


def test_uniform_scene_is_exact():
    sc = corridor(contrast=0.0)
    v = Renderer.of(EYE, sc).render((0, 0, 30.0), I3)
    assert np.max(np.abs(v - 0.5)) < 1e-14
