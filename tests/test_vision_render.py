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


@pytest.mark.parametrize("scene, p", [(corridor(), (0, 5, 50)), (corridor(ceiling_height_mm=120), (3, -20, 30)),
                                      (arena(), (10, -20, 40)), (noise_corridor(seed=1), (0, 0, 25))])
def test_numba_matches_numpy_reference(scene, p):
    r = Renderer.of(EYE, scene)
    R = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    # 1e-12 of the texture's total amplitude (64 noise components sum their last-bit differences)
    scale = max(1.0, max(s.texture.amplitude for s in scene.surfaces))
    assert np.max(np.abs(r.render(p, R) - r.render_reference(p, R))) <= 1e-12 * scale


def test_blurred_grating_closed_form():
    """Receptors on the equator at the centre of an arena with n vertical cycles: the luminance is a
    sinusoid of azimuth of angular wavelength 2 pi / n, blurred by exp(-pi^2 drho^2 / (4 ln2 lambda^2))."""
    eq = np.nonzero(np.abs(EYE.directions_E[:, 2]) < 1e-9)[0]
    assert eq.size >= 20
    drho = math.radians(EYE.acceptance_deg)
    for n, tol in ((6, 0.005), (12, 0.005), (18, 0.0075), (24, 0.015)):
        sc = arena(radius_mm=200.0, n_cycles=n, contrast=1.0)
        v = Renderer.of(EYE, sc).render((0, 0, 100.0), I3)[eq]
        az = np.arctan2(EYE.directions_E[eq, 1], EYE.directions_E[eq, 0])
        lam = 2 * math.pi / n
        expect = 0.5 + 0.5 * math.exp(-math.pi**2 * drho**2 / (4 * math.log(2) * lam**2)) * np.cos(n * az)
        # in units of the amplitude (contrast x mean); 0.5 % down to lambda = 30 deg, measured beyond
        assert np.max(np.abs(v - expect)) / 0.5 <= tol, n


def _floor_case(h_mm, min_depression_deg, every=4, n_grid=401):
    sc = floor(20.0)
    d = EYE.directions_E
    sel = np.nonzero(d[:, 2] < -math.sin(math.radians(min_depression_deg)))[0][::every]
    fine = render_fine(EYE, sc.arrays(), (0, 0, h_mm), I3, sel, n_grid=n_grid)
    v = Renderer.of(EYE, sc).render((0, 0, h_mm), I3)[sel]
    return np.max(np.abs(v - fine)) / 0.5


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
def test_against_finely_sampled_reference(h_mm, depression_deg, tol):
    """Error in units of the texture amplitude, receptors looking down by more than depression_deg,
    with the CURRENT method's measured tolerances (docs/vision.md). The fast case uses a subset."""
    fast = (h_mm, depression_deg) == (10.0, 45.0)
    assert _floor_case(h_mm, depression_deg, every=8 if fast else 4, n_grid=201 if fast else 401) <= tol


@pytest.mark.xfail(strict=True, reason="issue requirement (0.5 % of the contrast) not met by the current "
                                       "renderer at oblique/grazing views and edges; docs/vision.md")
def test_requirement_half_percent_oblique_views():
    assert _floor_case(20.0, 20.0, every=8, n_grid=201) <= 0.005


@pytest.mark.xfail(strict=True, reason="issue requirement (0.5 % for lambda >= 10 deg) not met: 2.5 % at 10 deg")
def test_requirement_half_percent_blurred_grating_10deg():
    eq = np.nonzero(np.abs(EYE.directions_E[:, 2]) < 1e-9)[0]
    drho = math.radians(EYE.acceptance_deg)
    sc = arena(radius_mm=200.0, n_cycles=36, contrast=1.0)
    v = Renderer.of(EYE, sc).render((0, 0, 100.0), I3)[eq]
    az = np.arctan2(EYE.directions_E[eq, 1], EYE.directions_E[eq, 0])
    expect = 0.5 + 0.5 * math.exp(-math.pi**2 * drho**2 / (4 * math.log(2) * (2 * math.pi / 36) ** 2)) * np.cos(36 * az)
    assert np.max(np.abs(v - expect)) / 0.5 <= 0.005


def test_distant_texture_fades_to_grey():
    sc = floor(20.0)
    v = Renderer.of(EYE, sc).render((0, 0, 500.0), I3)
    d = EYE.directions_E
    down = d[:, 2] < -0.35
    assert np.max(np.abs(v[down] - 0.5)) / 0.5 < 0.005  # 25 wavelengths up: grey to 0.5 %
    near = Renderer.of(EYE, sc).render((0, 0, 20.0), I3)
    assert np.max(np.abs(near[d[:, 2] < -0.9] - 0.5)) / 0.5 > 0.5  # close up the grating is seen
    # along the horizon the floor is grey at any height
    horizon = (d[:, 2] <= 0) & (d[:, 2] > -0.12)  # within 7 deg of the horizon
    assert horizon.sum() > 40
    assert np.max(np.abs(near[horizon] - 0.5)) / 0.5 < 0.04  # measured 3.2 % (docs/vision.md)


def test_uniform_scene_is_exact():
    sc = corridor(contrast=0.0)
    v = Renderer.of(EYE, sc).render((0, 0, 30.0), I3)
    assert np.max(np.abs(v - 0.5)) < 1e-14
