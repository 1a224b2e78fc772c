"""The soft rule (guf.vision.render.soft) and its tables (guf.vision.render.table): kernels against their
numpy twins, the tables against the rule at and between grid nodes, the lazily filled disk cache, the
fallbacks, and clear errors."""

import os

import numpy as np
import pytest

from guf.errors import GufError
from guf.vision.eye import Eye
from guf.vision.render import (AdaptiveSoft, CorridorTable, Renderer, SoftRule, layout_of, render_soft,
                               render_soft_reference, soft_integrals_reference)
from guf.vision.scene import arena, corridor, floor, noise_corridor, walls

EYE = Eye.icosphere()
I3 = np.eye(3)
YAW = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("scene, p, R", [(corridor(), (0, 5, 50), I3), (corridor(), (3, -44, 12), YAW),
                                         (corridor(ceiling_height_mm=120), (3, -20, 30), YAW),
                                         (floor(20.0), (0, 0, 7), I3)])
def test_soft_kernel_matches_numpy_twin(scene, p, R):
    """The compiled soft rule against its numpy twin, edges, horizons and a ceiling included."""
    rule = SoftRule.of(EYE, 21)
    a = scene.arrays()
    assert np.max(np.abs(render_soft(rule, a, p, R) - render_soft_reference(rule, a, p, R))) <= 1e-12


def test_soft_integrals_reproduce_the_value_at_any_phase():
    """M + sum amp Re[exp(i (k.p + phase)) T] is the receptor value at every x along the corridor: the
    integrals do not depend on x (the scene is invariant along x), the global phase carries it."""
    rule = SoftRule.of(EYE, 21)
    a = corridor().arrays()
    M0, T0 = soft_integrals_reference(rule, a, (0, 3, 40), I3)
    M1, T1 = soft_integrals_reference(rule, a, (17.3, 3, 40), I3)
    assert np.max(np.abs(M1 - M0)) <= 1e-13 and np.max(np.abs(T1 - T0)) <= 1e-13


def test_adaptive_rule_refines_only_where_needed():
    """The adaptive ladder keeps most receptors on the coarse grids and refines the hard ones; its value
    then agrees with a uniformly fine grid (81) to its tolerance."""
    ad = AdaptiveSoft.of(EYE, levels=(21, 41, 81))
    a = corridor().arrays()
    stats = []
    M, T = ad.integrals(a, (0, 0, 30), I3, stats)
    refined = stats[0]
    assert 0 < refined[0] < EYE.n_receptors / 2
    fine = render_soft(SoftRule.of(EYE, 81), a, (0, 0, 30), I3)
    from guf.vision.render.soft import combine
    v = combine(M, T, np.array([0, 0, 30.0]), a.geom, a.comp_start, a.comp, np.empty(EYE.n_receptors))
    # receptors that stopped at 41 differ from 81 by at most ~2x the tolerance
    assert np.max(np.abs(v - fine)) / 0.5 <= 3 * ad.tol


def test_layouts():
    assert layout_of(corridor().arrays()).kind == "corridor"
    assert layout_of(corridor(width_mm=60.0).arrays()).width == 60.0
    assert layout_of(floor(20.0).arrays()).kind == "floor"
    assert layout_of(walls().arrays()).kind == "walls"
    lay = layout_of(corridor(ceiling_height_mm=100.0).arrays())
    assert lay.kind == "corridor with ceiling" and lay.height == 100.0
    for sc in (arena(), noise_corridor(seed=1)):  # a cylinder; 192 noise components
        assert layout_of(sc.arrays()) is None, sc.name


def test_table_at_nodes_equals_the_rule_and_between_them_is_within_its_tolerance(tmp_path, monkeypatch):
    monkeypatch.setenv("GUF_CACHE_DIR", str(tmp_path))
    sc = corridor()
    tab = CorridorTable(EYE, sc, workers=2)
    u, v = tab.coords(np.array([0.0, 4.0, 25.0]))
    k, m = int(u), int(v)
    p = tab.node_pose(k, m)
    p[0] = 7.25
    out = np.empty(EYE.n_receptors)
    exact = render_soft(tab.adaptive, sc.arrays(), p, I3)
    assert np.max(np.abs(tab.render(p, out) - exact)) <= 1e-12
    # between nodes: the cubic interpolation (measured <= 0.02 % of the amplitude, docs/vision.md)
    for q in ((1.0, 4.3, 25.6), (-3.0, 3.1, 24.2)):
        got = tab.render(np.array(q), out)
        assert np.max(np.abs(got - render_soft(tab.adaptive, sc.arrays(), q, I3))) / 0.5 <= 5e-4


def test_table_cache_is_reused_and_damaged_entries_are_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("GUF_CACHE_DIR", str(tmp_path))
    sc = floor(20.0)
    a = CorridorTable(EYE, sc, workers=1)
    v1 = a.render(np.array([0.0, 0.0, 33.0]), np.empty(EYE.n_receptors)).copy()
    assert a.built == 4  # a floor's table is one-dimensional: 4 nodes per stencil
    files = sorted((tmp_path / "eye-tables" / a.key).glob("*.npy"))
    assert len(files) == 4
    b = CorridorTable(EYE, sc, workers=1)
    assert np.array_equal(b.render(np.array([0.0, 0.0, 33.0]), np.empty(EYE.n_receptors)), v1)
    assert b.built == 0  # every node loaded from the cache, bit for bit
    files[0].write_bytes(b"not a numpy file")
    c = CorridorTable(EYE, sc, workers=1)
    assert np.array_equal(c.render(np.array([0.0, 0.0, 33.0]), np.empty(EYE.n_receptors)), v1)
    assert c.built == 1
    assert not [f for f in os.listdir(files[0].parent) if f.endswith(".tmp")]


def test_renderer_falls_back_outside_the_table():
    """A turned head or a pose outside the grid renders by the ray-casting renderer of any pose (method "world",
    issue 17; the ring rule before it); inside, the table is used."""
    sc = corridor()
    auto = Renderer.of(EYE, sc)
    world = Renderer.of(EYE, sc, method="world")
    assert auto.table is not None and world.table is None
    assert np.array_equal(auto.render((0, 0, 30), YAW), world.render((0, 0, 30), YAW))
    assert np.array_equal(auto.render((0, 49.5, 30), I3), world.render((0, 49.5, 30), I3))  # 0.5 mm from a wall
    assert not np.array_equal(auto.render((0, 0, 30), I3), world.render((0, 0, 30), I3))
    assert Renderer.of(EYE, arena()).table is None  # a cylinder: the world renderer


def test_render_method_errors():
    with pytest.raises(GufError, match="unknown render method 'exact'"):
        Renderer.of(EYE, corridor(), method="exact")
    with pytest.raises(GufError, match="render method 'table': scene 'arena' is not made of planes along x"):
        Renderer.of(EYE, arena(), method="table")
    with pytest.raises(GufError, match="render method 'soft' covers scenes of planes"):
        Renderer.of(EYE, arena(), method="soft")
    with pytest.raises(GufError, match="n_grid must be an integer >= 5"):
        SoftRule.of(EYE, 3)


def test_soft_method_renders_any_attitude():
    """method="soft": the adaptive rule at every pose (here a turned head in a corridor with a ceiling)."""
    sc = corridor(ceiling_height_mm=120.0)
    r = Renderer.of(EYE, sc, method="soft")
    v = r.render((0, 10, 40), YAW)
    assert np.all(np.isfinite(v)) and 0.0 <= v.min() and v.max() <= 1.0
    assert np.array_equal(v, render_soft(r.soft, sc.arrays(), (0, 10, 40), YAW))
