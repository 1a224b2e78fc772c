"""Tests of guf.plant.morphology against the numbers of fmech and the paper (REFERENCE.md).

Authorities: REFERENCE.md (fmech's body and wing data, the paper's Table I),
the exact integral of a piecewise-linear chord, the invariance of eigenvalues
under rotation.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from guf.plant.morphology import Air, Body, Morphology, Wing, as_dict, describe

BETA = math.radians(25.0)
CHORD_TABLE = (0.0, 0.293, 0.574, 0.824, 0.945, 0.990, 0.974, 0.931, 0.838, 0.622, 0.0)  # REFERENCE


def _wing_moments(wing: Wing, n: int = 200_001):
    """Area and span moments of the linearly interpolated chord, by a fine trapezoid rule
    whose nodes include the table's (the integrand c r^k is then smooth between nodes:
    relative error ~1e-10)."""
    r = np.linspace(0.0, wing.length, n)
    c = wing.chord(r)
    S = np.trapezoid(c, r)
    return S, [np.trapezoid(c * r**k, r) for k in (1, 2, 3)]


# --------------------------------------------------------------------------
# body
# --------------------------------------------------------------------------
def test_body_mass_and_pitch_inertia():
    """Body mass 0.93148 mg, Iyy (paper's I) 0.4077 mg mm^2 in B (exact / 1e-15);
    with both wings (5.354 ug each) the fly is 0.9422 mg (1e-4)."""
    b = Body()
    assert b.mass == 0.93148
    assert b.inertia_B[1, 1] == pytest.approx(0.4077, abs=1e-15)
    m = Morphology()
    assert m.wing.mass == pytest.approx(5.354e-3, rel=1e-15)
    assert m.total_mass == pytest.approx(0.9422, abs=1e-4)
    assert m.weight == pytest.approx(m.total_mass * 0.00981, rel=1e-15)


def test_body_principal_moments():
    """The eigenvalues of inertia_B are REFERENCE's principal values 0.0725, 0.4038,
    0.4077 within 1e-3; inertia_B is symmetric, positive definite, and has the mesh
    tensor's eigenvalues (rotation invariance, 1e-14)."""
    b = Body()
    I = b.inertia_B
    np.testing.assert_allclose(I, I.T, atol=1e-15)
    ev = np.linalg.eigvalsh(I)
    np.testing.assert_allclose(ev, [0.0725, 0.4038, 0.4077], atol=1e-3)
    np.testing.assert_allclose(ev, np.linalg.eigvalsh(np.array(b.inertia_mesh)), atol=1e-14)
    assert ev.min() > 0
    assert ev[0] + ev[1] >= ev[2]  # triangle inequality of a physical inertia tensor
    # smallest moment about an axis close to the long axis (slender body): within 10 deg
    v = np.linalg.eigh(I)[1][:, 0]
    assert abs(v @ b.axis_parallel_B) > math.cos(math.radians(10.0))


def test_long_axis_65_deg_above_horizon():
    """At zero pitch the long axis e_P (tail to head) is 65 deg above the horizon and
    points forward; e_N is perpendicular to it in the x-z plane, ventral (forward-down);
    R_BM maps the mesh long axis +z_M onto e_P (1e-15)."""
    b = Body()
    eP, eN = b.axis_parallel_B, b.axis_normal_B
    assert math.degrees(math.atan2(eP[2], eP[0])) == pytest.approx(65.0, abs=1e-12)
    assert eP[1] == 0.0 and eN[1] == 0.0
    np.testing.assert_allclose([np.linalg.norm(eP), np.linalg.norm(eN), eP @ eN], [1, 1, 0], atol=1e-15)
    np.testing.assert_allclose(eP, [math.sin(BETA), 0, math.cos(BETA)], atol=1e-15)
    np.testing.assert_allclose(eN, [math.cos(BETA), 0, -math.sin(BETA)], atol=1e-15)
    np.testing.assert_allclose(b.R_BM @ np.array([0, 0, 1.0]), eP, atol=1e-15)
    assert b.body_angle == pytest.approx(BETA, abs=1e-15)


def test_hinges_symmetric_and_placed():
    """Hinges: 0.60 mm anterior along e_P, 0.36 mm lateral, 0.15 mm dorsal (-e_N) from the
    CG (REFERENCE, 1e-14); the right hinge is the mirror image of the left."""
    b = Body()
    hl, hr = b.hinge_left_B, b.hinge_right_B
    np.testing.assert_array_equal(hr, hl * np.array([1.0, -1.0, 1.0]))
    assert hl @ b.axis_parallel_B == pytest.approx(0.60, abs=1e-14)
    assert hl[1] == pytest.approx(0.36, abs=1e-15)
    assert hl @ (-b.axis_normal_B) == pytest.approx(0.15, abs=1e-14)
    assert hl[0] > 0 and hl[2] > 0  # ahead of and above the CG at zero pitch
    assert np.linalg.norm(hl) == pytest.approx(math.sqrt(0.60**2 + 0.36**2 + 0.15**2), abs=1e-14)


def test_body_aero_constants_are_table_I():
    """rho 0.0013, L 2.5, S 1.8, C_N 1.3, C_P 0.6, a_k and b_k of C_M (paper Table I, exact)."""
    b, air = Body(), Air()
    assert air.density == 0.0013
    assert (b.length, b.area, b.drag_normal, b.drag_parallel) == (2.5, 1.8, 1.3, 0.6)
    assert b.moment_sin == (0.0167, 0.0878, -0.005, -0.0063)
    assert b.moment_cos == (-0.0494, -0.0136, -0.0028, 0.0027)


# --------------------------------------------------------------------------
# wing
# --------------------------------------------------------------------------
def test_wing_area_and_mean_chord():
    """Area = exact integral of the linearly interpolated chord table (closed-form
    trapezoid, 1e-12 vs a fine quadrature); mean chord = area / R = 0.6994 within 1e-3;
    the chord reproduces the table at its nodes."""
    w = Wing()
    assert w.length == 2.5
    assert w.chord_table == CHORD_TABLE
    exact = (w.length / 10) * sum(CHORD_TABLE)  # both end chords are zero
    assert w.area() == pytest.approx(exact, rel=1e-12)
    S, _ = _wing_moments(w)
    assert w.area() == pytest.approx(S, rel=1e-9)
    assert w.area() / w.length == pytest.approx(0.6994, abs=1e-3)
    np.testing.assert_allclose(w.chord(np.linspace(0, w.length, 11)), CHORD_TABLE, atol=1e-15)
    assert w.chord(0.25 * 0.5) == pytest.approx(0.5 * 0.293, abs=1e-15)  # linear between nodes


def test_wing_nondimensional_radii():
    """r2 = sqrt(int c r^2 dr / S) / R = 0.585 within 2 % (REFERENCE); r1 = 0.537 and
    r3 = 0.622 within 2 % too."""
    w = Wing()
    S, (I1, I2, I3) = _wing_moments(w)
    R = w.length
    assert math.sqrt(I2 / S) / R == pytest.approx(0.585, rel=0.02)
    assert I1 / S / R == pytest.approx(0.537, rel=0.02)
    assert (I3 / S) ** (1 / 3) / R == pytest.approx(0.622, rel=0.02)


# --------------------------------------------------------------------------
# frozen parameter objects with units and sources
# --------------------------------------------------------------------------
@pytest.mark.parametrize("obj", [Air(), Body(), Wing(), Morphology()], ids=lambda o: type(o).__name__)
def test_parameter_objects_are_frozen(obj):
    """Assigning any field of a morphology object raises FrozenInstanceError."""
    for f in dataclasses.fields(obj):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, f.name, getattr(obj, f.name))
    with pytest.raises(dataclasses.FrozenInstanceError):
        obj.new_attribute = 1.0


def test_derived_arrays_cannot_be_modified_in_place():
    """The derived arrays of a frozen Body (R_BM, inertia_B, hinges, axes) are read-only:
    item assignment raises, so no caller can silently change a frozen object (e.g. the
    shared DEFAULT_MORPHOLOGY). Tried on a private instance so a failure leaks nowhere."""
    b = Body()
    for name in ("R_BM", "inertia_B", "hinge_left_B", "hinge_right_B", "axis_parallel_B", "axis_normal_B"):
        arr = getattr(b, name)
        with pytest.raises(ValueError):
            arr[..., 0] = 0.0


@pytest.mark.parametrize("obj", [Air(), Body(), Wing()], ids=lambda o: type(o).__name__)
def test_describe_gives_unit_and_source(obj):
    """describe() lists every field with its value and a non-empty unit and source."""
    rows = describe(obj)
    assert [r["name"] for r in rows] == [f.name for f in dataclasses.fields(obj)]
    for r in rows:
        assert isinstance(r["unit"], str) and r["unit"], r["name"]
        assert isinstance(r["source"], str) and r["source"], r["name"]
        assert r["value"] == getattr(obj, r["name"])


def test_as_dict_is_plain():
    """as_dict gives plain nested dicts and lists (JSON-able), same values."""
    import json

    d = as_dict(Morphology())
    assert d["body"]["mass"] == 0.93148
    assert d["wing"]["chord_table"] == list(CHORD_TABLE)
    json.dumps(d)
