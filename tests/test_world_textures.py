"""guf.vision.world.textures against exact computations: the pyramid against the periodic band-limited blur
computed independently (Dirichlet kernels), the image lookup against the exact FFT Gaussian convolution over
footprints from 0.3 texel to 10x the image, anisotropy to 20:1 at any orientation, the filtered square wave
against numerical convolution, the checks against their 2-D Fourier series, the 1/f noise's statistics, image
files written here, and the panorama lookup against the exact spherical (von Mises-Fisher) blur of spherical
harmonics (Funk-Hecke)."""

from __future__ import annotations

import math
import warnings

import imageio.v3 as iio
import numpy as np
import pytest
from numba import njit
from scipy.integrate import quad
from scipy.special import eval_legendre, ive

from guf.errors import GufError
from guf.vision.world import textures as T


def _pink(shape, seed, min_period=2.0):
    """A test's own 1/f noise of any shape (float64, mean 0.5, std 0.15; not clipped)."""
    rng = np.random.default_rng(seed)
    H, W = shape
    f = np.hypot(np.fft.fftfreq(H)[:, None], np.fft.rfftfreq(W)[None, :])
    amp = np.where((f > 0) & (f <= 1.0 / min_period), 1.0 / np.where(f > 0, f, 1.0), 0.0)
    X = np.fft.rfft2(rng.standard_normal(shape))
    x = np.fft.irfft2(amp * X / np.abs(X), s=shape)
    return 0.5 + 0.15 * x / x.std()


def _blur_matrix(n: int, n_out: int, sigma: float) -> np.ndarray:
    """(n_out, n): the periodic band-limited interpolant of a length-n signal (Nyquist term cos(pi t) for even
    n) blurred by a Gaussian of std sigma (input samples), at the centres of n_out pixels over the period."""
    y = (np.arange(n_out) + 0.5) * n / n_out - 0.5
    t = y[:, None] - np.arange(n)[None, :]
    out = np.ones_like(t)
    for f in range(1, (n + 1) // 2):
        out += 2.0 * math.exp(-2.0 * math.pi**2 * sigma**2 * (f / n) ** 2) * np.cos(2.0 * math.pi * f * t / n)
    if n % 2 == 0:
        out += math.exp(-2.0 * math.pi**2 * sigma**2 / 4.0) * np.cos(math.pi * t)
    return out / n


# --------------------------------------------------------------------------
# pyramid and packing
# --------------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(32, 32), (24, 40), (15, 21)])
def test_pyramid_levels_are_the_exact_periodic_gaussian_blur(shape):
    """Level k = the image blurred by PYRAMID_SIGMA 2^k texels at the level's pixel centres, to float32."""
    img = np.random.default_rng(1).random(shape)
    first, lev, data = T.pack_images([img])
    H, W = shape
    n = int(first[1])
    assert T.unpack_level(first, lev, data, 0, n - 1).shape == (1, 1)
    assert abs(T.unpack_level(first, lev, data, 0, n - 1)[0, 0] - img.mean()) < 1e-7
    np.testing.assert_array_equal(T.unpack_level(first, lev, data, 0, 0), img.astype(np.float32))
    for k in range(1, n - 1):
        Hk, Wk = T.level_shape(H, W, k)
        s = T.PYRAMID_SIGMA * 2.0**k
        expect = _blur_matrix(H, Hk, s) @ img @ _blur_matrix(W, Wk, s).T
        got = T.unpack_level(first, lev, data, 0, k)
        assert got.shape == (Hk, Wk) == (max(1, -(-H // 2**k)), max(1, -(-W // 2**k)))
        assert np.max(np.abs(got - expect)) < 1e-6


def test_panorama_pyramid_blurs_over_the_poles():
    """A panorama's levels: the top half of the blur of its double cover (the copy below it upside down and
    turned by half the width), so that a pole's rows mix with the same pole's other side."""
    img = np.random.default_rng(2).random((16, 32))
    first, lev, data = T.pack_images([img], panorama=[True])
    doubled = np.vstack([img, np.roll(img[::-1], 16, axis=1)])
    for k in range(1, int(first[1]) - 1):
        Hk, Wk = T.level_shape(16, 32, k)
        s = T.PYRAMID_SIGMA * 2.0**k
        expect = (_blur_matrix(32, 2 * Hk, s) @ doubled @ _blur_matrix(32, Wk, s).T)[:Hk]
        assert np.max(np.abs(T.unpack_level(first, lev, data, 0, k) - expect)) < 1e-6
    el = 0.5 * np.pi - (np.arange(16) + 0.5) * np.pi / 16
    w = np.cos(el)[:, None] * np.ones((1, 32))
    assert abs(T.unpack_level(first, lev, data, 0, int(first[1]) - 1)[0, 0] - np.sum(w * img) / np.sum(w)) < 1e-7


def test_pack_images_layout():
    """Several images one after another: img_first rows, (offset, h, w, 0) levels tiling img_data (float32)."""
    imgs = [np.random.default_rng(3).random((8, 8)), np.random.default_rng(4).random((5, 12))]
    first, lev, data = T.pack_images(imgs)
    assert first.dtype == np.int64 and lev.dtype == np.int64 and data.dtype == np.float32
    assert first[0] == 0 and first[-1] == lev.shape[0] and lev.shape[1] == 4 and np.all(lev[:, 3] == 0)
    assert np.all(lev[1:, 0] == lev[:-1, 0] + lev[:-1, 1] * lev[:-1, 2])
    assert lev[-1, 0] + lev[-1, 1] * lev[-1, 2] == data.size
    np.testing.assert_array_equal(T.unpack_level(first, lev, data, 1, 0), imgs[1].astype(np.float32))
    with pytest.raises(T.TextureError):
        T.unpack_level(first, lev, data, 1, 99)
    with pytest.raises(T.TextureError):
        T.pack_images(imgs, panorama=[True])
    with pytest.raises(T.TextureError):
        T.gaussian_pyramid(np.array([[0.0, np.nan]]))


# --------------------------------------------------------------------------
# the image lookup against the exact Gaussian convolution
# --------------------------------------------------------------------------
@njit(cache=True)
def _samples(img_id, xs, ys, sxx, sxy, syy, first, lev, data):
    out = np.empty(xs.size)
    for k in range(xs.size):
        out[k] = T.image_sample(img_id, xs[k], ys[k], sxx, sxy, syy, first, lev, data)
    return out


MINORS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0, 1.3, 1.7, 2.2, 3.0, 4.0, 5.5, 7.5, 10.0, 14.0, 20.0, 28.0, 40.0,
          56.0, 80.0, 160.0, 640.0)


def _sweep(img, others=()):
    """Max error / luminance range per minor std (texels) over anisotropy 1..20 and 6 orientations, at 24
    points spread over three periods."""
    first, lev, data = T.pack_images(list(others) + [img])
    img_id = len(others)
    im32 = T.unpack_level(first, lev, data, img_id, 0).astype(float)
    H, W = img.shape
    rng = np.random.default_rng(5)
    xs, ys = rng.uniform(-W, 2 * W, 24), rng.uniform(-H, 2 * H, 24)
    span = im32.max() - im32.min()
    worst = {}
    for sm in MINORS:
        for an in (1.0, 1.5, 3.0, 7.0, 20.0):
            for th in np.linspace(0.0, np.pi, 7)[:-1] + 0.1:
                sM = sm * an
                c, s = math.cos(th), math.sin(th)
                sxx, syy = sM**2 * c * c + sm**2 * s * s, sM**2 * s * s + sm**2 * c * c
                sxy = (sM**2 - sm**2) * c * s
                ref = T.image_sample_reference(im32, xs, ys, sxx, sxy, syy)
                got = _samples(img_id, xs, ys, sxx, sxy, syy, first, lev, data)
                worst[sm] = max(worst.get(sm, 0.0), float(np.max(np.abs(got - ref))) / span)
    return worst


def test_image_sample_requirement_on_natural_statistics():
    """Issue requirement: within 1 % of the image's luminance range of the exact Gaussian convolution, 1/f noise
    (natural-image statistics, content up to the Nyquist frequency), anisotropy to 20:1 at any orientation, for
    minor footprints from 0.6 texel to 10x the image (measured: 0.67 % at 0.6, <= 0.4 % from 0.7 on, 64^2 and
    48 x 80). Below 0.6 texel the error is the content near the Nyquist frequency, which no compact kernel
    reproduces: measured 1.4 % at 0.5, 2.4 % at 0.4, 3.5 % at 0.3."""
    for img in (T.noise_image(5, 64), _pink((48, 80), 1)):
        worst = _sweep(img)
        for sm, e in worst.items():
            tol = 0.005 if sm >= 0.7 else 0.01 if sm >= 0.6 else 0.02 if sm >= 0.45 else 0.04
            assert e <= tol, f"minor {sm} texel: {100 * e:.2f} % of the range"


def test_image_sample_band_limited_texture_down_to_0p3_texel():
    """Texture without content near the Nyquist frequency (1/f noise down to a 4-texel period; odd sizes, one
    image packed after another): within 0.5 % of the range from 0.3 texel to 10x the image (measured 0.4 %)."""
    worst = _sweep(_pink((37, 50), 2, 4.0), others=[np.random.default_rng(0).random((9, 9))])
    assert max(worst.values()) <= 0.005, worst


def test_image_sample_large_footprints_and_degenerate_covariances():
    """A footprint the size of the image or larger returns its mean; a point sample and a line footprint (the
    anisotropy clamped) return finite values in the image's range."""
    img = T.noise_image(8, 32)
    first, lev, data = T.pack_images([img])
    mean = T.unpack_level(first, lev, data, 0, int(first[1]) - 1)[0, 0]
    for s2, tol in ((32.0**2, 1e-4), ((10 * 32.0) ** 2, 1e-7)):
        assert abs(T.image_sample(0, 3.3, -7.1, s2, 0.3 * s2, s2, first, lev, data) - mean) < tol
    im = T.unpack_level(first, lev, data, 0, 0)
    for sxx, sxy, syy in ((0.0, 0.0, 0.0), (25.0, 0.0, 0.0), (4.0, 4.0, 4.0), (1e6, 0.0, 1e-3)):
        v = T.image_sample(0, 10.2, 5.7, sxx, sxy, syy, first, lev, data)
        assert math.isfinite(v) and im.min() - 0.1 <= v <= im.max() + 0.1
    # a point sample at a pixel centre is (nearly) the pixel
    assert abs(T.image_sample(0, 10.5, 5.5, 0.0, 0.0, 0.0, first, lev, data) - im[5, 10]) < 0.05


# --------------------------------------------------------------------------
# square wave and checks
# --------------------------------------------------------------------------
def _sq(x):
    return 1.0 if (x - math.floor(x)) < 0.5 else -1.0


def _sq_convolved(x, s):
    """The square wave convolved with N(0, s^2) by adaptive quadrature split at the edges."""
    lo, hi = -12.0 * s, 12.0 * s
    cuts = sorted({x - 0.5 * k for k in range(math.floor(2 * (x - hi)) - 1, math.ceil(2 * (x - lo)) + 2)
                   if lo < x - 0.5 * k < hi})
    pts = [lo] + cuts + [hi]
    g = lambda t: _sq(x - t) * math.exp(-0.5 * (t / s) ** 2) / (s * math.sqrt(2 * math.pi))  # noqa: E731
    return sum(quad(g, a, b, epsabs=1e-13, epsrel=1e-13, limit=200)[0] for a, b in zip(pts[:-1], pts[1:]))


@pytest.mark.parametrize("s", [1e-4, 3e-3, 0.02, 0.05, 0.0599, 0.06, 0.061, 0.1, 0.25, 0.6, 1.0])
def test_square_wave_filtered_against_numerical_convolution(s):
    """Within 1e-6 of the numerical convolution (measured < 1e-12), either side of the edge-sum / Fourier switch
    (SQUARE_SWITCH = 0.06 period); the numpy twin agrees to 1e-12."""
    xs = np.linspace(-1.3, 2.2, 23)
    got = np.array([T.square_wave_filtered(x, s) for x in xs])
    ref = np.array([_sq_convolved(x, s) for x in xs])
    assert np.max(np.abs(got - ref)) < 1e-6
    assert np.max(np.abs(T.square_wave_filtered_np(xs, s) - got)) < 1e-12


def test_square_wave_filtered_limits_and_symmetries():
    """s -> 0: the square wave (0 on an edge); large s: 0; period 1, odd about an edge, sign flip by 1/2."""
    for x in (0.1, 0.3, 0.49, 0.51, 0.9, -0.2, 7.7):
        assert T.square_wave_filtered(x, 0.0) == _sq(x)
        assert abs(T.square_wave_filtered(x, 1e-9) - _sq(x)) < 1e-12
        assert abs(T.square_wave_filtered(x, 1.3)) < 1e-12
        # the first harmonic alone at s = 0.7
        first = 4 / math.pi * math.exp(-2 * math.pi**2 * 0.49) * math.sin(2 * math.pi * x)
        assert abs(T.square_wave_filtered(x, 0.7) - first) < 1e-12
        for s in (0.01, 0.07, 0.3):
            v = T.square_wave_filtered(x, s)
            assert abs(T.square_wave_filtered(x + 3.0, s) - v) < 1e-12
            assert abs(T.square_wave_filtered(x + 0.5, s) + v) < 1e-12
            assert abs(T.square_wave_filtered(-x, s) + v) < 1e-12
    assert abs(T.square_wave_filtered(0.0, 0.01)) < 1e-15 and abs(T.square_wave_filtered(0.5, 0.2)) < 1e-12


def _checker_exact(u, v, suu, suv, svv, M=401):
    """The +-1 checkerboard sq(u) sq(v) (periods) blurred by the Gaussian [[suu, suv], [suv, svv]] (periods^2):
    its Fourier series sum over odd m, n of 16 / (pi^2 m n) sin(2 pi m u) sin(2 pi n v), term by term."""
    m = np.arange(1, M + 1, 2)[:, None]
    n = np.arange(1, M + 1, 2)[None, :]
    c = 8.0 / (math.pi**2 * m * n)
    e1 = c * np.exp(-2 * math.pi**2 * (m * m * suu - 2 * m * n * suv + n * n * svv))
    e2 = c * np.exp(-2 * math.pi**2 * (m * m * suu + 2 * m * n * suv + n * n * svv))
    return np.array([np.sum(e1 * np.cos(2 * math.pi * (m * a - n * b)) - e2 * np.cos(2 * math.pi * (m * a + n * b)))
                     for a, b in zip(np.ravel(u), np.ravel(v))])


def test_checker_filtered_aligned_exact_and_45_degree_error_as_documented():
    """Aligned with the checks: the exact blur (1e-9). At 45 deg: exact when isotropic; elongated, the error
    stated in checker_filtered's docstring (0.40 at 2:1 with the minor std 1/16 period, 0.93 at 20:1)."""
    g = np.linspace(0.0, 1.0, 21)[:-1] + 0.0125
    U, V = (a.ravel() for a in np.meshgrid(g, g))
    # aligned, sizes 2 and 3 mm, phases
    su, sv = 0.09, 0.02
    got = np.array([T.checker_filtered(2 * a - 0.2, 3 * b + 0.1, 2.0, 3.0, 0.1, -1 / 30, 4 * su**2, 9 * sv**2)
                    for a, b in zip(U, V)])
    assert np.max(np.abs(got - _checker_exact(U, V, su**2, 0.0, sv**2))) < 1e-9
    np.testing.assert_allclose(T.checker_filtered_np(U, V, 1.0, 1.0, 0.0, 0.0, su**2, sv**2),
                               [T.checker_filtered(a, b, 1.0, 1.0, 0.0, 0.0, su**2, sv**2) for a, b in zip(U, V)],
                               atol=1e-12)

    def err45(minor, aniso):
        s1 = minor * aniso
        suu = (s1**2 + minor**2) / 2
        suv = (s1**2 - minor**2) / 2
        return np.max(np.abs(T.checker_filtered_np(U, V, 1.0, 1.0, 0.0, 0.0, suu, suu)
                             - _checker_exact(U, V, suu, suv, suu)))

    assert err45(1 / 16, 1.0) < 1e-9
    assert 0.3 < err45(1 / 16, 2.0) <= 0.41
    assert err45(1 / 32, 20.0) <= 0.94
    assert err45(1 / 4, 4.0) <= 0.07


# --------------------------------------------------------------------------
# 1/f noise
# --------------------------------------------------------------------------
def _spectrum_slope(img, min_period=2.0):
    """The slope of log amplitude against log frequency of the radially averaged amplitude spectrum."""
    n = img.shape[0]
    A = np.abs(np.fft.fft2(img - img.mean()))
    f = np.hypot(np.fft.fftfreq(n)[:, None], np.fft.fftfreq(n)[None, :])
    edges = np.geomspace(2.0 / n, 1.0 / min_period, 16)
    fm, am = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (f >= a) & (f < b)
        fm.append(np.exp(np.mean(np.log(f[sel]))))
        am.append(np.exp(np.mean(np.log(A[sel]))))
    return np.polyfit(np.log(fm), np.log(am), 1)[0]


def test_noise_image_statistics_and_reproducibility():
    """Bit for bit the same for a seed, different for another; mean and RMS contrast as asked (1e-9), in
    [0, 1] without clipping (no pixel on a bound), the radially averaged amplitude spectrum's slope within 0.1
    of -exponent, nothing above 1 / min_period_px."""
    a = T.noise_image(11, 256)
    assert np.array_equal(a, T.noise_image(11, 256)) and not np.array_equal(a, T.noise_image(12, 256))
    assert a.shape == (256, 256) and a.dtype == np.float64 and a.min() >= 0.0 and a.max() <= 1.0
    assert abs(a.mean() - 0.5) < 1e-9 and abs(a.std() / a.mean() - 0.3) < 1e-9
    assert a.min() > 0.0 and a.max() < 1.0
    for e in (0.5, 1.0, 2.0):
        img = T.noise_image(3, 128, exponent=e, contrast_rms=0.2, mean=0.4)
        assert abs(_spectrum_slope(img) + e) < 0.1
        assert abs(img.mean() - 0.4) < 1e-9 and abs(img.std() / img.mean() - 0.2) < 1e-9
    img = T.noise_image(4, 128, min_period_px=8.0)
    f = np.hypot(np.fft.fftfreq(128)[:, None], np.fft.fftfreq(128)[None, :])
    A = np.abs(np.fft.fft2(img))
    assert np.max(A[f > 1 / 8 + 1e-9]) < 1e-12 * np.max(A[(f > 0)])
    for bad in (dict(size_px=1), dict(mean=1.5), dict(contrast_rms=-0.1), dict(min_period_px=1.0)):
        with pytest.raises(T.TextureError):
            T.noise_image(1, **{**dict(size_px=16), **bad})


# --------------------------------------------------------------------------
# image files
# --------------------------------------------------------------------------
def _lin(v8):
    v = np.asarray(v8, float)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def test_load_image_gray_rgb_16_bit_alpha(tmp_path):
    """8-bit gray, RGB, RGBA (alpha ignored), gray + alpha, 16-bit gray: sRGB-decoded relative luminance with
    the Rec. 709 weights; srgb=False keeps the values."""
    g8 = np.array([[0, 64, 128], [200, 250, 255]], np.uint8)
    iio.imwrite(tmp_path / "g8.png", g8)
    np.testing.assert_allclose(T.load_image(tmp_path / "g8.png"), _lin(g8 / 255.0), atol=1e-12)
    np.testing.assert_allclose(T.load_image(tmp_path / "g8.png", srgb=False), g8 / 255.0, atol=1e-12)
    rgb = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255]], [[128, 64, 32], [255, 255, 255], [0, 0, 0]]], np.uint8)
    iio.imwrite(tmp_path / "rgb.png", rgb)
    expect = _lin(rgb / 255.0) @ np.array([0.2126, 0.7152, 0.0722])
    got = T.load_image(tmp_path / "rgb.png")
    assert got.shape == (2, 3) and got.dtype == np.float64
    np.testing.assert_allclose(got, expect, atol=1e-12)
    np.testing.assert_allclose(got[0], [0.2126, 0.7152, 0.0722], atol=1e-12)
    rgba = np.concatenate([rgb, np.full((2, 3, 1), 7, np.uint8)], axis=2)
    iio.imwrite(tmp_path / "rgba.png", rgba)
    np.testing.assert_allclose(T.load_image(tmp_path / "rgba.png"), expect, atol=1e-12)
    la = np.stack([g8, np.full_like(g8, 3)], axis=2)
    iio.imwrite(tmp_path / "la.png", la)
    np.testing.assert_allclose(T.load_image(tmp_path / "la.png"), _lin(g8 / 255.0), atol=1e-12)
    g16 = np.array([[0, 1000, 32768], [50000, 65000, 65535]], np.uint16)
    iio.imwrite(tmp_path / "g16.png", g16)
    assert iio.imread(tmp_path / "g16.png").dtype == np.uint16  # the file really is 16-bit
    np.testing.assert_allclose(T.load_image(tmp_path / "g16.png"), _lin(g16 / 65535.0), atol=1e-12)
    iio.imwrite(tmp_path / "c.jpg", np.full((8, 8, 3), 128, np.uint8))
    assert abs(T.load_image(tmp_path / "c.jpg").mean() - _lin(128 / 255.0)) < 0.01


def test_load_image_errors_name_the_file_in_one_line(tmp_path):
    """Missing, not a file, empty, not an image, NaN: a TextureError (a GufError) of one line naming the file."""
    (tmp_path / "notes.png").write_text("not\nan image\n")
    (tmp_path / "empty.png").write_bytes(b"")
    nan = np.ones((4, 4), np.float32)
    nan[1, 2] = np.nan
    with warnings.catch_warnings():  # imageio's note on its vendored tifffile
        warnings.simplefilter("ignore", DeprecationWarning)
        iio.imwrite(tmp_path / "nan.tif", nan)
    cases = {"missing.png": "does not exist", ".": "is not a file", "empty.png": "is empty",
             "notes.png": "cannot be read as an image", "nan.tif": "NaN"}
    for name, words in cases.items():
        p = tmp_path / name
        with pytest.raises(T.TextureError) as ei:
            T.load_image(p)
        msg = str(ei.value)
        assert isinstance(ei.value, GufError) and "\n" not in msg and str(p) in msg and words in msg, msg


# --------------------------------------------------------------------------
# panoramas
# --------------------------------------------------------------------------
K1 = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
K2 = np.array([0.9, 0.1, -0.2]) / np.linalg.norm([0.9, 0.1, -0.2])
TERMS = ((1, K1, 0.25), (8, K2, 0.15), (20, K1, 0.1))  # (degree l, axis, amplitude) of zonal harmonics


def _pano_function(d, blur=None):
    """0.5 + sum amp P_l(d . axis) at unit directions d (..., 3); blur: the vMF concentration kappa, each
    degree then multiplied by the Funk-Hecke factor I_{l+1/2}(kappa) / I_{1/2}(kappa)."""
    out = 0.5
    for l, k, a in TERMS:
        lam = 1.0 if blur is None else ive(l + 0.5, blur) / ive(0.5, blur)
        out = out + a * lam * eval_legendre(l, d @ k)
    return out


def _panorama(H=256, W=512, yaw=0.0):
    el = 0.5 * np.pi - (np.arange(H) + 0.5) * np.pi / H
    az = -np.pi + (np.arange(W) + 0.5) * 2 * np.pi / W + yaw
    E, A = np.meshgrid(el, az, indexing="ij")
    return _pano_function(np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1))


def test_panorama_sample_against_exact_spherical_blur():
    """Zonal harmonics of degree 1, 8 and 20 blurred by a von Mises-Fisher footprint (Funk-Hecke, exact): within
    0.5 % of the range for sigma 2 to 10 deg at any elevation including the poles (measured 0.42 %), 1.5 % at
    30 deg (1.2 %); the brute-force reference agrees to 1e-4 (the panorama's own sampling)."""
    img = _panorama()
    span = img.max() - img.min()
    first, lev, data = T.pack_images([np.zeros((4, 4)), img], panorama=[False, True])
    for sig_deg, tol in ((2.0, 0.005), (3.2, 0.005), (10.0, 0.005), (30.0, 0.015)):
        s = math.radians(sig_deg)
        for el_deg in (0.0, 30.0, 60.0, 80.0, 88.0, 89.9, 90.0, -45.0, -89.0, -90.0):
            for az_deg in (0.0, 77.0, 180.0):
                e, a = math.radians(el_deg), math.radians(az_deg)
                d = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
                exact = _pano_function(d, blur=1.0 / s**2)
                got = T.panorama_sample(1, d[0] * 2, d[1] * 2, d[2] * 2, 0.0, s, first, lev, data)
                assert abs(got - exact) <= tol * span, (sig_deg, el_deg, az_deg, (got - exact) / span)
                if sig_deg in (3.2, 30.0) and az_deg == 77.0:
                    assert abs(T.panorama_sample_reference(img, d, 0.0, s) - exact) <= 1e-4 * span


def test_panorama_yaw_offset_turns_the_image():
    """An image sampled with yaw_offset equals the same scene drawn turned by yaw_offset."""
    yaw = 2 * math.pi * 37 / 128
    plain = _panorama(64, 128)
    turned = np.roll(plain, -37, axis=1)  # column i of turned shows azimuth az_i + yaw
    f1, l1, d1 = T.pack_images([plain], panorama=[True])
    f2, l2, d2 = T.pack_images([turned], panorama=[True])
    for d in ((1.0, 0.2, 0.1), (-0.3, 0.8, 0.5), (0.1, 0.0, -0.99)):
        a = T.panorama_sample(0, *d, 0.0, 0.06, f1, l1, d1)
        b = T.panorama_sample(0, *d, yaw, 0.06, f2, l2, d2)
        assert abs(a - b) < 1e-6


def _checker_series(x, y, a, b, c, cut=13.0):
    """The blurred checkerboard's Fourier series term by term (numpy): sum over odd m > 0, odd n > 0, both signs,
    of -sgn 8 / (pi^2 m n) exp(-2 pi^2 q) cos(2 pi (m x + sgn n y)), q = m^2 a + 2 sgn m n b + n^2 c, the terms
    with 2 pi^2 q below cut."""
    M = np.arange(1, 400, 2)[:, None]
    N = np.arange(1, 400, 2)[None, :]
    out = 0.0
    for sgn in (-1.0, 1.0):
        q = M * M * a + 2 * sgn * M * N * b + N * N * c
        keep = 2 * np.pi**2 * q < cut
        term = -sgn * 8 / (np.pi**2 * M * N) * np.exp(-2 * np.pi**2 * q) * np.cos(2 * np.pi * (M * x + sgn * N * y))
        out += term[keep].sum()
    return out


@pytest.mark.parametrize("major, minor, angle", [(0.3, 0.3, 0.0), (0.2, 0.05, 0.4), (1.0, 0.05, 1.1),
                                                 (0.1, 0.02, 2.5), (3.0, 0.12, 0.7)])
def test_the_checker_series_by_recurrence_is_the_series_term_by_term(major, minor, angle):
    """textures._checker_fourier sums its terms along n by recurrences of the phase and the Gaussian: the same
    sum as the terms one by one, to 1e-12 of the amplitude (footprints round, long, thin and oblique)."""
    ca, sa = math.cos(angle), math.sin(angle)
    a = major**2 * ca**2 + minor**2 * sa**2
    c = major**2 * sa**2 + minor**2 * ca**2
    b = (major**2 - minor**2) * ca * sa
    for x, y in ((0.13, 0.71), (0.5, 0.02), (0.87, 0.33)):
        assert T._checker_fourier(x, y, a, b, c) == pytest.approx(_checker_series(x, y, a, b, c), abs=1e-12)


def test_the_filtered_checker_is_its_series_near_corners():
    """checker_filtered_cov near the checks' corners (whichever exact sum it takes) against the series term by
    term: within 1e-4 of the amplitude for round to 1:20 footprints of 0.03-0.3 period at any orientation."""
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(300):
        major = 10 ** rng.uniform(-1.5, -0.5)
        minor = major * 10 ** rng.uniform(-1.3, 0.0)
        ang = rng.uniform(0, math.pi)
        ca, sa = math.cos(ang), math.sin(ang)
        a = major**2 * ca**2 + minor**2 * sa**2
        c = major**2 * sa**2 + minor**2 * ca**2
        b = (major**2 - minor**2) * ca * sa
        x, y = 0.5 * rng.integers(0, 2) + rng.normal(0, 0.05), 0.5 * rng.integers(0, 2) + rng.normal(0, 0.05)
        worst = max(worst, abs(T.checker_filtered_cov(x, y, a, b, c) - _checker_series(x, y, a, b, c)))
    assert worst < 1e-4


def test_the_checker_by_mehler_series_is_the_exact_blur():
    """textures._checker_mehler (the checker near a corner for footprints to MEHLER_SMAX period and correlations
    in the checker's axes to MEHLER_RHO) against two other exact sums: the Fourier series term by term, cut at
    exp(-30) (footprints of 0.02 period and more, where 400 harmonics reach that cut), and the conditional
    integral (Gauss-Legendre pieces, ~1e-9): within 3e-6 of the amplitude; and checker_filtered_cov takes it
    there."""
    rng = np.random.default_rng(7)
    worst_series = worst_cond = 0.0
    for k in range(400):
        sa = 10 ** rng.uniform(-2.5, math.log10(T.MEHLER_SMAX))
        sc = min(T.MEHLER_SMAX, sa * 10 ** rng.uniform(-0.5, 0.5))
        rho = rng.uniform(-T.MEHLER_RHO, T.MEHLER_RHO)
        x, y = 0.5 * rng.integers(-4, 4) + rng.normal(0, 2 * sa), 0.5 * rng.integers(-4, 4) + rng.normal(0, 2 * sc)
        a, b, c = sa * sa, rho * sa * sc, sc * sc
        v = T._checker_mehler(x, y, sa, sc, rho)
        assert abs(T.checker_filtered_cov(x, y, a, b, c) - v) < 1e-14 or abs(x - round(2 * x) / 2) > 6 * sa \
            or abs(y - round(2 * y) / 2) > 6 * sc
        cond = (T._checker_conditional(x, y, sa, sc, rho) if sa >= sc else T._checker_conditional(y, x, sc, sa, rho))
        worst_cond = max(worst_cond, abs(v - cond))
        if min(sa, sc) >= 0.02:
            worst_series = max(worst_series, abs(v - _checker_series(x, y, a, b, c, cut=30.0)))
    assert worst_cond < 3e-6
    assert worst_series < 3e-6
