"""Textures of a world: image pyramids, 1/f noise, and the pre-filtered lookups the ray caster calls.

Every lookup returns the luminance of a surface (or of the background) convolved with a Gaussian footprint,
so that distant or oblique texture fades to its mean instead of aliasing. The layout of the arrays they read
is guf.vision.world.layout's (``img_first``, ``img_level``, ``img_data``).

Images and their pyramid
------------------------
An image I (H, W) is a periodic function of the texel coordinates (x along the width, y along the height,
level-0 texels, pixel (i, j) centred at (i + 0.5, j + 0.5)): the periodic band-limited (trigonometric)
interpolant of its pixels, the Nyquist terms of even sizes split evenly between +f and -f so that it is real.
That is the function whose Gaussian convolution an FFT computes, and the one the lookups approximate.

Pyramid (:func:`gaussian_pyramid`): level 0 is the image; level k >= 1 has H_k = ceil(H / 2^k) rows and
W_k = ceil(W / 2^k) columns (at least 1; the spacing H / H_k, W / W_k is 2^k texels for sizes divisible by 2^k)
and holds the samples, at its own pixel centres ((i + 0.5) W / W_k, (j + 0.5) H / H_k), of the image convolved
with the isotropic periodic Gaussian of standard deviation ``PYRAMID_SIGMA * 2^k`` level-0 texels (0.6 * 2^k:
0.6 of the level's own texel). The blur is applied and the samples are taken exactly in the Fourier domain. The
last level (1 x 1) holds the image mean (a panorama's: its solid-angle mean). Why 0.6 texel: the lookup reads a
level only when the footprint exceeds the level's blur by at least ``EWA_MIN_RESIDUAL`` squared texels of that
level, and the error it then makes is the spectrum folded by the level's sampling, exp(-2 pi^2 c^2 q / (c^2 +
q)) of a frequency's content at worst (c = 0.6 the level blur and q = 0.4 the residual, in texels of the level:
0.02); a narrower level blur folds more, a wider one sends the lookup to finer (costlier) levels.

Image lookup (:func:`image_sample`)
-----------------------------------
Elliptical weighted averaging (EWA) with an exact Gaussian: of the levels whose blur is narrower than the
footprint by at least ``EWA_MIN_RESIDUAL`` (level texels squared) along the footprint's minor axis, the
coarsest is read, and its texels within ``EWA_RADIUS`` (Mahalanobis) of the point are summed with the weights of
the residual Gaussian (requested covariance minus the level's blur), the weights normalised to sum 1. The
weights are carried from texel to texel by their ratios, themselves geometric (along a row and down to the
next): a few multiplications a texel and six exponentials a lookup. The level's content is so blurred exactly
in band; the error is the folded spectrum and the truncation: <= 0.4 % of the luminance range on 1/f noise for
footprints of 0.7 texel and more (0.7 % at 0.6), at any anisotropy to 20:1 and orientation
(tests/test_world_textures.py). Footprints narrower than ``EWA_SHARP_FLOOR`` texels^2 at level 0
(magnification) use the Gaussian widened to that floor and sharpened back by its second-order inverse,
(1 - v/2 lap + v^2/8 lap^2) G, v the widening: an interpolation kernel with the Gaussian blur built in. There
the error is the image's content near the Nyquist frequency, which no compact kernel reproduces (a 12 x 12
windowed band-limited Gaussian still misses by 1.6 %): on 1/f noise reaching the Nyquist frequency 1.4 % of the
range at 0.5 texel, 3.5 % at 0.3; 0.4 % when the noise stops at a 4-texel period. The anisotropy is clamped to
``MAX_ANISOTROPY`` (the minor axis widened), which bounds the cost: about pi 3^2 q texels (q the minor residual
in the level's texels^2, 0.4 .. 2.7) times the anisotropy.

Speed (one core of a shared 2-vCPU VM, NUMBA_NUM_THREADS=1, 512^2 image): isotropic footprints 0.25-0.33 us a
lookup for points walking over the image, 0.45 us at random points (cache misses); 0.6 us at anisotropy 2,
0.9 at 3, 1.3 at 5, 3.8 at 20 (the cost grows with the footprint's area in texels of the level read, about
1.5 ns a texel and 15 ns a row, plus 0.1 us to set up). :func:`panorama_sample` (an exponential a texel):
0.5-1 us; :func:`square_wave_filtered` 35-90 ns; :func:`checker_filtered` 0.18 us.

Why not trilinear: blending two levels 2x apart to reach a blur in between is a mixture of two Gaussians, not a
Gaussian; on 1/f noise it is wrong by 2 % of the range, twice the target, before any tap error.

Square waves and checks
-----------------------
:func:`square_wave_filtered` is the exact Gaussian blur of the +-1 square wave (edge sum of normal CDFs for
narrow footprints, Fourier series for wide ones); :func:`checker_filtered` the separable product of two.

Panoramas
---------
:func:`panorama_sample` integrates an equirectangular image over the sphere with a spherical Gaussian footprint
(weights by the true angle between the ray and each texel's direction, times the texel's solid angle), so it
needs no special case at the poles: a footprint over a pole takes every azimuth of the rows it covers. Its
pyramid is built as a panorama (``panorama=True``): blurred on the sphere's double cover (the image and its copy
turned by 180 deg in azimuth, upside down) so that the blur near a pole reaches over it to the other side of
the pole, not to the other pole. Against the exact von Mises-Fisher blur: <= 0.5 % of the range for footprints
of 2-10 deg at every elevation, poles included, 1.2 % at 30 deg (the level's blur, isotropic in texels, is not
on the sphere).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
from numba import njit

from guf.errors import GufError
from guf.kernels import KERNEL, stack_f64
from guf.vision.render.special import fsincos, norm_cdf, norm_cdf_np

#: level k's blur: a Gaussian of standard deviation PYRAMID_SIGMA * 2^k level-0 texels (k >= 1)
PYRAMID_SIGMA = 0.6
#: the lookup's truncation of its Gaussian weights: the Mahalanobis radius
EWA_RADIUS = 3.0
#: the least residual variance (squared texels of the level read) along the footprint's minor axis
EWA_MIN_RESIDUAL = 0.4
#: at level 0, footprints narrower than this (texels^2) use the sharpened kernel widened to it
EWA_SHARP_FLOOR = 0.6
#: the largest anisotropy (major / minor standard deviation) the image lookup honours; beyond, the minor axis
#: is widened (the cost of a lookup grows with the anisotropy)
MAX_ANISOTROPY = 32.0
#: square_wave_filtered: the edge sum below this blur (periods), the Fourier series above
SQUARE_SWITCH = 0.06
_INV_A2 = 1.0 / (MAX_ANISOTROPY * MAX_ANISOTROPY)
_C2 = PYRAMID_SIGMA * PYRAMID_SIGMA
_R2 = EWA_RADIUS * EWA_RADIUS
_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi
_LOG2E = 1.4426950408889634
_LN2 = 0.6931471805599453
_I6, _I24, _I120, _I720 = 1.0 / 6.0, 1.0 / 24.0, 1.0 / 120.0, 1.0 / 720.0
_I5040, _I40320, _I362880 = 1.0 / 5040.0, 1.0 / 40320.0, 1.0 / 362880.0
#: 2^n for n = -1075 .. 1023 (the compiled exp's table)
_POW2 = np.ldexp(1.0, np.arange(-1075, 1024))
#: 1 / (2 k + 1), k = 0 .. 4095 (the square wave's harmonics)
_INV_ODD = 1.0 / (2.0 * np.arange(4096) + 1.0)
#: exp(-k / 16) for k = 0 .. 1024 (the compiled weights' exp on [-64, 0])
_EXP16 = np.exp(-np.arange(1025) / 16.0)


class TextureError(GufError):
    """An image file that cannot be used as a texture (missing, unreadable, empty or not finite), or bad
    arguments to a texture builder."""


# --------------------------------------------------------------------------
# builders (numpy, once per world)
# --------------------------------------------------------------------------
def _frequency_bins(n: int):
    """The frequency bins (cycles per period) of a length-n periodic signal, the Nyquist bin of an even n split
    in two (+n/2 and -n/2, half weight each): (bins (m,) int, weights (m,), FFT index (m,) int)."""
    k = np.arange(n)
    f = np.where(k <= n // 2, k, k - n)
    w = np.ones(n)
    if n % 2 == 0:
        f = np.r_[f, -(n // 2)]
        w = np.r_[w, 0.5]
        w[n // 2] = 0.5
        k = np.r_[k, n // 2]
    return f.astype(np.int64), w, k.astype(np.int64)


def _resample_blurred(F: np.ndarray, shape, out_shape, sigma: float) -> np.ndarray:
    """Samples at the pixel centres of a (out_shape) grid over the same period of the trigonometric
    interpolant whose 2-D FFT is F (of an image of ``shape``) blurred by an isotropic Gaussian of std sigma
    (input texels), computed exactly from the spectrum (folded onto the output grid)."""
    H, W = shape
    Ho, Wo = out_shape
    out = []
    parts = []
    for n, no in ((H, Ho), (W, Wo)):
        f, w, k = _frequency_bins(n)
        g = np.exp(-2.0 * np.pi**2 * sigma**2 * (f / n) ** 2) * w
        keep = g > 1e-20
        delta = 0.5 * n / no - 0.5  # output pixel 0's centre in input index coordinates
        parts.append((f[keep], g[keep] * np.exp(2j * np.pi * f[keep] * delta / n), k[keep], no))
    (fy, gy, ky, _), (fx, gx, kx, _) = parts
    sub = F[np.ix_(ky, kx)] * gy[:, None] * gx[None, :]
    D1 = np.zeros((Ho, sub.shape[1]), complex)
    np.add.at(D1, fy % Ho, sub)
    D = np.zeros((Wo, Ho), complex)
    np.add.at(D, fx % Wo, D1.T)
    out = np.fft.ifft2(D.T).real * (Ho * Wo) / (H * W)
    return out


def level_shape(height: int, width: int, level: int) -> tuple[int, int]:
    """(rows, columns) of pyramid level ``level`` of an image of height x width texels: ceil(n / 2^level), at
    least 1."""
    return max(1, -(-height // 2**level)), max(1, -(-width // 2**level))


def _solid_angle_mean(image: np.ndarray) -> float:
    """The mean of an equirectangular image weighted by its rows' solid angles (cos of the elevation)."""
    H = image.shape[0]
    el = 0.5 * np.pi - (np.arange(H) + 0.5) * np.pi / H
    w = np.cos(el)
    return float(np.sum(image.mean(axis=1) * w) / np.sum(w))


def gaussian_pyramid(image: np.ndarray, panorama: bool = False) -> list[np.ndarray]:
    """The Gaussian pyramid of an image (H, W) (float, luminance): a list of float64 arrays, level 0 the image.

    Level k >= 1 has shape :func:`level_shape` (H, W, k) and holds, at its pixel centres, the image's
    trigonometric interpolant convolved with the periodic isotropic Gaussian of std ``PYRAMID_SIGMA * 2^k``
    level-0 texels (0.6 of the level's texel; module docstring), exactly (Fourier). The last level is 1 x 1:
    the mean. With ``panorama`` the image is an equirectangular panorama (row 0 the zenith): the blur is done on
    the sphere's double cover (the image stacked on its copy flipped upside down and turned by half the width),
    so that near a pole it reaches over the pole, and the last level is the solid-angle mean.
    """
    img = np.asarray(image, dtype=float)
    if img.ndim != 2 or img.size == 0:
        raise TextureError(f"an image must be a non-empty 2-D array, got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise TextureError("an image must be finite (it has NaN or inf)")
    H, W = img.shape
    if panorama:
        doubled = np.vstack([img, np.roll(img[::-1], W // 2, axis=1)])
        if W % 2:  # a half-texel turn: shift the copy in the Fourier domain
            Fw = np.fft.fft(img[::-1], axis=1)
            fx = np.fft.fftfreq(W)
            doubled[H:] = np.fft.ifft(Fw * np.exp(-2j * np.pi * fx * (W / 2.0)), axis=1).real
        F = np.fft.fft2(doubled)
        src_shape = (2 * H, W)
    else:
        F = np.fft.fft2(img)
        src_shape = (H, W)
    levels = [img.copy()]
    k = 1
    while True:
        Hk, Wk = level_shape(H, W, k)
        if Hk == 1 and Wk == 1:
            levels.append(np.full((1, 1), _solid_angle_mean(img) if panorama else img.mean()))
            return levels
        sigma = PYRAMID_SIGMA * 2.0**k
        if panorama:
            levels.append(_resample_blurred(F, src_shape, (2 * Hk, Wk), sigma)[:Hk])
        else:
            levels.append(_resample_blurred(F, src_shape, (Hk, Wk), sigma))
        k += 1


def pack_images(images: list[np.ndarray], panorama=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(img_first (I + 1,) int64, img_level (L, 4) int64, img_data (D,) float32) of the images (list of (H, W)
    float arrays), each as its :func:`gaussian_pyramid`, in the layout of guf.vision.world.layout (levels
    row-major, one after another). ``panorama``: None, or one bool per image (True: an equirectangular
    panorama, whose pyramid is blurred over the poles; :func:`panorama_sample` expects it)."""
    flags = [False] * len(images) if panorama is None else [bool(p) for p in panorama]
    if len(flags) != len(images):
        raise TextureError(f"panorama needs one flag per image: {len(flags)} flags for {len(images)} images")
    first, rows, chunks = [0], [], []
    offset = 0
    for im, pano in zip(images, flags):
        for lev in gaussian_pyramid(im, panorama=pano):
            rows.append((offset, lev.shape[0], lev.shape[1], 0))
            chunks.append(np.ascontiguousarray(lev, dtype=np.float32).ravel())
            offset += lev.size
        first.append(len(rows))
    img_level = np.array(rows, dtype=np.int64).reshape(-1, 4)
    img_data = np.concatenate(chunks).astype(np.float32) if chunks else np.zeros(0, np.float32)
    return np.array(first, dtype=np.int64), img_level, img_data


def unpack_level(img_first: np.ndarray, img_level: np.ndarray, img_data: np.ndarray, image_id: int,
                 level: int) -> np.ndarray:
    """Level ``level`` of image ``image_id`` as an (H_k, W_k) float32 array (a view of img_data)."""
    n = int(img_first[image_id + 1] - img_first[image_id])
    if not 0 <= level < n:
        raise TextureError(f"image {image_id} has levels 0..{n - 1}, not {level}")
    off, h, w, _ = (int(v) for v in img_level[img_first[image_id] + level])
    return img_data[off:off + h * w].reshape(h, w)


def _srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB decoding of values in [0, 1]."""
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def load_image(path, srgb: bool = True) -> np.ndarray:
    """An image file (PNG, JPEG, anything imageio reads) as relative luminance (H, W) float64 in [0, 1].

    8- and 16-bit integers are scaled by their full range (floats are taken as they are); with ``srgb`` (the
    default: what PNG and JPEG files hold) the values are decoded from sRGB to linear light (IEC 61966-2-1), and
    colour is combined with the Rec. 709 luminance weights (0.2126 R + 0.7152 G + 0.0722 B) after decoding;
    ``srgb=False`` for files that hold linear values. An alpha channel is ignored. 16-bit grey PNGs keep their
    depth; imageio's Pillow backend reads 16-bit colour PNGs at 8 bits (a Pillow limitation). Raises
    :class:`TextureError` (one line, naming the file) for a missing, unreadable, empty or non-finite image.
    """
    p = Path(path)
    if not p.exists():
        raise TextureError(f"image file {p} does not exist")
    if not p.is_file():
        raise TextureError(f"image file {p} is not a file")
    if p.stat().st_size == 0:
        raise TextureError(f"image file {p} is empty")
    try:
        import imageio.v3 as iio
        with warnings.catch_warnings():  # imageio's notes on its legacy plugins, tried on the way
            warnings.simplefilter("ignore", DeprecationWarning)
            a = np.asarray(iio.imread(p))
    except Exception as e:  # imageio raises many types for a file it cannot decode
        msg = str(e).strip()
        reason = ("not in a format imageio can decode" if "Could not find a backend" in msg
                  else (msg.splitlines() or [type(e).__name__])[0])
        raise TextureError(f"image file {p} cannot be read as an image: {reason}") from None
    if a.size == 0 or a.ndim not in (2, 3):
        raise TextureError(f"image file {p} holds no 2-D image (array of shape {a.shape})")
    if a.ndim == 3 and a.shape[2] not in (1, 2, 3, 4):
        raise TextureError(f"image file {p} has {a.shape[2]} channels (1 to 4 expected)")
    if a.dtype == np.bool_:
        v = a.astype(float)
    elif np.issubdtype(a.dtype, np.integer):
        v = a.astype(float) / float(np.iinfo(a.dtype).max)
    else:
        v = a.astype(float)
    if not np.all(np.isfinite(v)):
        raise TextureError(f"image file {p} has NaN or infinite values")
    if v.ndim == 3:
        c = v.shape[2]
        v = v[..., :3] if c >= 3 else v[..., :1]  # alpha (the 2nd or 4th channel) ignored
    v = np.clip(v, 0.0, 1.0)
    if srgb:
        v = _srgb_to_linear(v)
    if v.ndim == 3:
        v = v[..., 0] if v.shape[2] == 1 else v @ np.array([0.2126, 0.7152, 0.0722])
    return np.ascontiguousarray(v, dtype=float)


def noise_image(seed: int, size_px: int = 512, exponent: float = 1.0, contrast_rms: float = 0.3,
                mean: float = 0.5, min_period_px: float = 2.0, max_iterations: int = 100) -> np.ndarray:
    """A seeded periodic random texture (size_px, size_px) float64 in [0, 1] with an amplitude spectrum
    |f|^-exponent (exponent 1: natural-image statistics) for 1 / size_px <= |f| <= 1 / min_period_px (cycles per
    pixel) and none elsewhere, mean ``mean`` and RMS contrast ``contrast_rms`` (std(L) / mean).

    The phases are those of the FFT of seeded white Gaussian noise (numpy Generator of ``seed``: the same seed
    gives the same array, bit for bit, on one machine). At the defaults the Gaussian field leaves [0, 1] at
    0.08 % of its pixels on average (0.14 % at most over 20 seeds; by up to 0.27): instead of clipping it, the
    field is projected alternately onto [0.01, 0.99] and back onto the exact amplitude spectrum and RMS
    (keeping the phases) until it lies in [0, 1] (at most ``max_iterations`` rounds; 5-40 measured over seeds,
    sizes 128-512 and min periods 2-8 px, 0.1-0.5 s at 512 px), so that nothing is clipped: the mean, the RMS
    contrast and the amplitude spectrum are exact (to rounding), only the phases are nudged. A contrast too high
    for [0, 1] does not converge in ``max_iterations`` and is then clipped (its RMS falling short). Returns
    (size_px, size_px) float64.
    """
    n = int(size_px)
    if n < 2 or n != size_px:
        raise TextureError(f"noise size_px must be an integer >= 2, got {size_px!r}")
    if not (0.0 < mean < 1.0):
        raise TextureError(f"noise mean must lie in (0, 1), got {mean!r}")
    if not (contrast_rms >= 0.0 and math.isfinite(contrast_rms)):
        raise TextureError(f"noise contrast_rms must be >= 0, got {contrast_rms!r}")
    if not (min_period_px >= 2.0):
        raise TextureError(f"noise min_period_px must be >= 2 (the Nyquist period), got {min_period_px!r}")
    if not math.isfinite(exponent):
        raise TextureError(f"noise exponent must be finite, got {exponent!r}")
    rng = np.random.default_rng(seed)
    phase = np.fft.rfft2(rng.standard_normal((n, n)))
    phase /= np.maximum(np.abs(phase), 1e-300)
    f = np.hypot(np.fft.fftfreq(n)[:, None], np.fft.rfftfreq(n)[None, :])
    band = (f > 0) & (f <= 1.0 / min_period_px + 1e-12)
    amp = np.zeros_like(f)
    amp[band] = f[band] ** -float(exponent)
    std = contrast_rms * mean

    def field(ph):
        x = np.fft.irfft2(amp * ph, s=(n, n))
        s = x.std()
        return x * (std / s) + mean if s > 0 else np.full((n, n), float(mean))

    x = field(phase)
    for _ in range(int(max_iterations)):
        if x.min() >= 0.0 and x.max() <= 1.0:
            return x
        # project onto [0.01, 0.99] (aiming inside the bounds converges in a few tens of rounds; onto [0, 1]
        # itself the projections stall a hair outside), then back onto the spectrum and the RMS
        X = np.fft.rfft2(np.clip(x, 0.01, 0.99))
        x = field(X / np.maximum(np.abs(X), 1e-300))
    return np.clip(x, 0.0, 1.0)


# --------------------------------------------------------------------------
# image lookup (compiled)
# --------------------------------------------------------------------------
@njit(inline="always", **KERNEL)
def _exp(x):
    """exp(x) of a real x: 2^n (a table) times a degree-9 polynomial, |relative error| < 1e-11 (0 below -745,
    inf above 709)."""
    if x < -745.0:
        return 0.0
    if x > 709.0:
        return math.inf
    t = x * _LOG2E
    n = math.floor(t + 0.5)
    f = (t - n) * _LN2
    p = 1.0 + f * (1.0 + f * (0.5 + f * (_I6 + f * (_I24 + f * (_I120 + f * (_I720 + f * (_I5040 + f * (
        _I40320 + f * _I362880))))))))
    return p * _POW2[int(n) + 1075]


@njit(inline="always", **KERNEL)
def _exp_weight(x):
    """exp(x) for x <= 0 (a weight): a table of exp(-k / 16) times a degree-4 polynomial, |relative error| <
    3e-10 down to -64, 0 below."""
    if x < -64.0:
        return 0.0
    k = int(0.5 - 16.0 * x)
    f = x + k * 0.0625
    return _EXP16[k] * (1.0 + f * (1.0 + f * (0.5 + f * (_I6 + f * _I24))))


@njit(inline="always", **KERNEL)
def _run_sum(data, p, si, m, g, r, eA, e2A, e4A):
    """(sum w_k data[p + k si], sum w_k, w_m, r_m) over k < m for the Gaussian run w_0 = g, w_{k+1} = w_k r_k,
    r_{k+1} = r_k eA (e2A = eA^2, e4A = eA^4): two interleaved chains (even and odd k) for speed."""
    sv0 = 0.0
    sv1 = 0.0
    s0 = 0.0
    s1 = 0.0
    g0 = g
    g1 = g * r
    q0 = r * r * eA  # w_{k+2} / w_k for even k
    q1 = q0 * e2A  # and for odd k
    for _ in range(m >> 1):
        sv0 += g0 * data[p]
        s0 += g0
        sv1 += g1 * data[p + si]
        s1 += g1
        g0 *= q0
        g1 *= q1
        q0 *= e4A
        q1 *= e4A
        r *= e2A
        p += 2 * si
    if m & 1:
        sv0 += g0 * data[p]
        s0 += g0
        g0 *= r
        r *= eA
    return sv0 + sv1, s0 + s1, g0, r


@njit(inline="always", **KERNEL)
def _ewa_rows(data, off, no, ni, so, si, Oc, Ic, qoo, qio, qii, v0):
    """Sum of a level's texels (at data[off:], no outer by ni inner, strides so, si) weighted by the Gaussian
    of covariance [[qii, qio], [qio, qoo]] (inner, outer; texels^2) centred at (Ic, Oc) (texel index
    coordinates, periodic), truncated at EWA_RADIUS, the weights normalised; v0 > 0: the sharpened kernel
    (1 - v0/2 lap + v0^2/8 lap^2) G (module docstring).

    The weight W(i, j) = exp(-(A di^2 + 2 B di do + C do^2) / 2) is carried from texel to texel by its ratios
    R (to the next inner texel) and K (to the next outer one), themselves geometric: six exponentials a call."""
    det = qoo * qii - qio * qio
    idet = 1.0 / det
    A = qoo * idet
    B = -qio * idet
    C = qii * idet
    inv_qoo = 1.0 / qoo
    slope = qio * inv_qoo
    sq = math.sqrt(qoo)
    ro = EWA_RADIUS * sq
    j0 = int(math.ceil(Oc - ro))
    j1 = int(math.floor(Oc + ro))
    sA = math.sqrt(det) * inv_qoo * sq  # 1 / sqrt(A) = sqrt(det / qoo)
    eA = _exp(-A)
    e2A = eA * eA
    e4A = e2A * e2A
    eB = _exp(-B)
    eC = _exp(-C)
    ieA = 1.0 / eA
    ieB = 1.0 / eB
    tr = A + C
    trp2 = A * A + 2.0 * B * B + C * C
    # the cursor: texel (ic_, j) with its weight W and ratios R, K
    do = j0 - Oc
    ic_ = int(math.floor(Ic + slope * do))
    di = ic_ - Ic
    W = _exp(-0.5 * (A * di * di + 2.0 * B * di * do + C * do * do))
    R = _exp(-A * (di + 0.5) - B * do)
    K = _exp(-C * (do + 0.5) - B * di)
    jj = j0 % no
    ii_ = ic_ % ni  # the cursor's column in the level
    sw = 0.0
    swv = 0.0
    for j in range(j0, j1 + 1):
        do = j - Oc
        e2 = _R2 - do * do * inv_qoo
        if e2 > 0.0:
            hw = math.sqrt(e2) * sA
            ic = Ic + slope * do
            i0 = int(math.ceil(ic - hw))
            i1 = int(math.floor(ic + hw))
            # move the cursor along the row to i0
            while ic_ < i0:
                W *= R
                R *= eA
                K *= eB
                ic_ += 1
                ii_ += 1
                if ii_ == ni:
                    ii_ = 0
            while ic_ > i0:
                R *= ieA
                W /= R
                K *= ieB
                ic_ -= 1
                ii_ -= 1
                if ii_ < 0:
                    ii_ = ni - 1
            cnt = i1 - i0 + 1
            if cnt > 0:
                ii = ii_
                base = off + jj * so
                g = W
                r = R
                if v0 == 0.0:
                    while cnt > 0:
                        m = min(cnt, ni - ii)
                        a, b, g, r = _run_sum(data, base + ii * si, si, m, g, r, eA, e2A, e4A)
                        swv += a
                        sw += b
                        cnt -= m
                        ii = 0
                else:
                    di = i0 - Ic
                    while cnt > 0:
                        m = min(cnt, ni - ii)
                        p = base + ii * si
                        for _ in range(m):
                            u1 = A * di + B * do
                            u2 = B * di + C * do
                            lap = u1 * u1 + u2 * u2 - tr
                            upu = u1 * (A * u1 + B * u2) + u2 * (B * u1 + C * u2)
                            w = g * (1.0 - 0.5 * v0 * lap + 0.125 * v0 * v0 * (2.0 * trp2 - 4.0 * upu + lap * lap))
                            swv += w * data[p]
                            sw += w
                            g *= r
                            r *= eA
                            p += si
                            di += 1.0
                        cnt -= m
                        ii = 0
        # the cursor down one row
        W *= K
        K *= eC
        R *= eB
        jj += 1
        if jj == no:
            jj = 0
    return swv / sw if sw > 0.0 else math.nan


@njit(inline="always", **KERNEL)
def _level_for(lam2, r0, nlev, H0, W0, img_level):
    """(L, s2): the coarsest level L whose blur s2 (level-0 texels^2; 0 for level 0) leaves a residual of at
    least EWA_MIN_RESIDUAL of its texels^2 under lam2 (level-0 texels^2); level 0 if none."""
    L = 0
    s2L = 0.0
    s2 = _C2
    qw = EWA_MIN_RESIDUAL * W0 * W0
    qh = EWA_MIN_RESIDUAL * H0 * H0
    for k in range(1, nlev):
        s2 *= 4.0
        d = lam2 - s2
        wk = img_level[r0 + k, 2]
        hk = img_level[r0 + k, 1]
        # d >= EWA_MIN_RESIDUAL * (level texel)^2 along both axes, the texel W0 / wk by H0 / hk
        if d * (wk * wk) >= qw and d * (hk * hk) >= qh:
            L = k
            s2L = s2
        else:
            break
    return L, s2L


@njit(**KERNEL)
def image_sample(img_id, x, y, sxx, sxy, syy, img_first, img_level, img_data):
    """Image ``img_id`` (periodic; x along the width, y along the height, level-0 texels, pixel centres at
    integer + 0.5) convolved with the Gaussian of covariance [[sxx, sxy], [sxy, syy]] (level-0 texels^2,
    positive semi-definite) at (x, y): float luminance.

    EWA on the coarsest pyramid level that keeps the residual Gaussian resolved (module docstring); footprints
    reaching the image's size return its mean; anisotropy beyond MAX_ANISOTROPY is clamped (minor axis
    widened); a covariance with a negative eigenvalue is clipped to its positive part (a negative one reads
    as a point sample). Returns NaN for a non-finite point or covariance."""
    r0 = img_first[img_id]
    nlev = img_first[img_id + 1] - r0
    H0 = img_level[r0, 1]
    W0 = img_level[r0, 2]
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(sxx + sxy + syy)):
        return math.nan
    x = x % W0  # one period (exact): small indices
    y = y % H0
    hs = 0.5 * (sxx + syy)
    hd = 0.5 * (sxx - syy)
    rad = math.sqrt(hd * hd + sxy * sxy)
    lam1 = hs + rad
    lam2 = hs - rad
    if lam1 < 0.0:
        sxx = sxy = syy = lam1 = lam2 = 0.0
    floor = lam1 * _INV_A2
    if lam2 < floor:
        # widen along the minor eigenvector (sxy, lam2 - sxx) or (lam2 - syy, sxy), whichever is longer
        ax, ay = sxy, lam2 - sxx
        bx, by = lam2 - syy, sxy
        na = ax * ax + ay * ay
        nb = bx * bx + by * by
        if nb > na:
            ax, ay, na = bx, by, nb
        dl = floor - lam2
        if na > 0.0:
            sxx += dl * ax * ax / na
            sxy += dl * ax * ay / na
            syy += dl * ay * ay / na
        else:
            sxx += dl
            syy += dl
        lam2 = floor
    L, s2L = _level_for(lam2, r0, nlev, H0, W0, img_level)
    off = img_level[r0 + L, 0]
    if L == nlev - 1:
        return float(img_data[off])
    HL = img_level[r0 + L, 1]
    WL = img_level[r0 + L, 2]
    ax = WL / W0
    ay = HL / H0
    X = x * ax - 0.5
    Y = y * ay - 0.5
    v0 = 0.0
    if L == 0 and lam2 < EWA_SHARP_FLOOR:
        v0 = EWA_SHARP_FLOOR - max(lam2, 0.0)
    qxx = (sxx - s2L + v0) * ax * ax
    qxy = sxy * ax * ay
    qyy = (syy - s2L + v0) * ay * ay
    if qyy <= qxx:  # fewer rows than columns: rows outer
        return _ewa_rows(img_data, off, HL, WL, WL, 1, Y, X, qyy, qxy, qxx, v0)
    return _ewa_rows(img_data, off, WL, HL, 1, WL, X, Y, qxx, qxy, qyy, v0)


def image_sample_reference(image: np.ndarray, x, y, sxx, sxy, syy) -> np.ndarray:
    """The exact value :func:`image_sample` approximates: the image's trigonometric interpolant (module
    docstring) convolved with the Gaussian [[sxx, sxy], [sxy, syy]] (level-0 texels^2, scalars) at the points
    (x, y) (arrays, texels), by its Fourier series: (n,) float."""
    img = np.asarray(image, dtype=float)
    H, W = img.shape
    F = np.fft.fft2(img)
    fy, wy, ky = _frequency_bins(H)
    fx, wx, kx = _frequency_bins(W)
    FY = (fy / H)[:, None]
    FX = (fx / W)[None, :]
    G = np.exp(-2.0 * np.pi**2 * (sxx * FX**2 + 2.0 * sxy * FX * FY + syy * FY**2)) * wy[:, None] * wx[None, :]
    M = F[np.ix_(ky, kx)] * G / (H * W)
    x = np.atleast_1d(np.asarray(x, dtype=float))
    y = np.atleast_1d(np.asarray(y, dtype=float))
    Ex = np.exp(2j * np.pi * np.outer(x - 0.5, fx / W))
    Ey = np.exp(2j * np.pi * np.outer(y - 0.5, fy / H))
    return np.einsum("nh,hw,nw->n", Ey, M, Ex).real


# --------------------------------------------------------------------------
# square waves and checks (compiled)
# --------------------------------------------------------------------------
@njit(**KERNEL)
def square_wave_filtered(x, s):
    """The +-1 square wave of period 1 (sq(x) = +1 for frac(x) < 1/2, -1 otherwise) convolved with a Gaussian
    of std s (periods, >= 0) at x (periods): float in [-1, 1], exact to ~1e-12.

    s < SQUARE_SWITCH: sq(x) corrected by the normal-CDF tail of every edge within 8.5 s; otherwise the
    Fourier series sum over odd n of 4 / (pi n) exp(-2 pi^2 n^2 s^2) sin(2 pi n x) to 1e-13."""
    u = x - math.floor(x)
    base = 1.0 if u < 0.5 else -1.0
    if s < SQUARE_SWITCH:
        if s <= 0.0:
            return base
        w = 8.5 * s
        inv = 1.0 / s
        k0 = int(math.ceil(2.0 * (u - w)))
        k1 = int(math.floor(2.0 * (u + w)))
        out = base
        for k in range(k0, k1 + 1):
            e = 0.5 * k
            z = (u - e) * inv
            # edge at e: +2 (rising) at integers, -2 (falling) at half-integers
            step = 2.0 if (k & 1) == 0 else -2.0
            t = norm_cdf(-abs(z))
            out += -step * t if u >= e else step * t
        return out
    a = 2.0 * math.pi**2 * s * s
    if a > 30.0:  # the first harmonic 4/pi exp(-a) < 1.2e-13
        return 0.0
    sn, cs = fsincos(_TWO_PI * u)
    c2 = 2.0 * (cs * cs - sn * sn)  # 2 cos(2 theta): sin((n + 2) theta) = c2 sin(n theta) - sin((n - 2) theta)
    g = _exp(-a)  # exp(-a n^2) for n = 1
    rr = _exp(-8.0 * a)
    r = rr  # g_{n+2} / g_n = exp(-a (4 n + 4)), for n = 1; then times rr each step
    s_prev = -sn
    s_n = sn
    out = g * s_n
    k = 1
    while g > 1e-13:
        g *= r
        r *= rr
        s_next = c2 * s_n - s_prev
        s_prev = s_n
        s_n = s_next
        out += g * _INV_ODD[k] * s_n
        k += 1
    return out * (4.0 / math.pi)


def square_wave_filtered_np(x, s) -> np.ndarray:
    """:func:`square_wave_filtered` over arrays (broadcast): the numpy twin (edge sum for s < SQUARE_SWITCH,
    Fourier series otherwise, the same formulas)."""
    x, s = np.broadcast_arrays(np.asarray(x, float), np.asarray(s, float))
    u = x - np.floor(x)
    base = np.where(u < 0.5, 1.0, -1.0)
    out = np.empty(u.shape)
    small = s < SQUARE_SWITCH
    if np.any(small):
        us, ss = u[small], s[small]
        o = base[small].copy()
        pos = ss > 0
        for k in range(-2, 5):  # edges k / 2 within 8.5 s < 0.68 of u in [0, 1)
            e = 0.5 * k
            z = np.where(pos, (us - e) / np.where(pos, ss, 1.0), np.inf)
            step = 2.0 if k % 2 == 0 else -2.0
            t = np.where(np.abs(us - e) <= 8.5 * ss, norm_cdf_np(-np.abs(z)), 0.0)
            o += np.where(us >= e, -step * t, step * t)
        out[small] = o
    big = ~small
    if np.any(big):
        ub, sb = u[big], s[big]
        acc = np.zeros(ub.shape)
        nmax = int(np.ceil(np.sqrt(32.0 / (2 * np.pi**2)) / sb.min())) + 3
        for n in range(1, nmax + 1, 2):
            acc += np.exp(-2.0 * np.pi**2 * n * n * sb * sb) / n * np.sin(2.0 * np.pi * n * ub)
        out[big] = acc * 4.0 / np.pi
    return out


@njit(**KERNEL)
def checker_filtered(u, v, size_u, size_v, phase_u, phase_v, suu, svv):
    """The separable Gaussian blur of the +-1 checkerboard sq(u / size_u + phase_u) sq(v / size_v + phase_v)
    (u, v, sizes mm; phases periods; suu, svv the footprint's variances along u and v, mm^2):
    sq_f(u / size_u + phase_u, sqrt(suu) / size_u) * sq_f(v / size_v + phase_v, sqrt(svv) / size_v), sq_f
    :func:`square_wave_filtered`. Exact for a footprint aligned with the checks (or isotropic); the covariance
    suv is ignored, and for an elongated footprint at 45 deg to the checks that is a poor approximation: the
    footprint then runs along a diagonal of the board, which is all one colour, so the exact value stays near
    +-1 while the product blurs both square waves. Measured against the exact 2-D Fourier series (max over a
    period, of the +-1 amplitude), minor std 1/32 .. 1/8 of a period: 0.34-0.40 at anisotropy 2:1, 0.44-0.68 at
    4:1, 0.72-0.83 at 8:1, up to 0.93 at 20:1; with the minor std 1/4 of a period 0.07; 0 isotropic
    (tests/test_world_textures.py). Use the exact series when the footprint is oblique and elongated."""
    return (square_wave_filtered(u / size_u + phase_u, math.sqrt(suu) / size_u)
            * square_wave_filtered(v / size_v + phase_v, math.sqrt(svv) / size_v))


def checker_filtered_np(u, v, size_u, size_v, phase_u, phase_v, suu, svv) -> np.ndarray:
    """:func:`checker_filtered` over arrays (broadcast): the numpy twin."""
    return (square_wave_filtered_np(np.asarray(u) / size_u + phase_u, np.sqrt(suu) / size_u)
            * square_wave_filtered_np(np.asarray(v) / size_v + phase_v, np.sqrt(svv) / size_v))


# --------------------------------------------------------------------------
# panoramas (compiled)
# --------------------------------------------------------------------------
@njit(**KERNEL)
def panorama_sample(img_id, dx, dy, dz, yaw_offset, sigma_rad, img_first, img_level, img_data):
    """Equirectangular image ``img_id`` (x: azimuth atan2(dy, dx) - yaw_offset over [-pi, pi) across the
    width; y: elevation from +pi/2 at row 0 to -pi/2 at the last row) seen along the direction (dx, dy, dz)
    (any length > 0) through an isotropic spherical Gaussian footprint of std sigma_rad (rad): float luminance.

    The sum runs over the texels of the coarsest pyramid level that keeps the footprint resolved, weighted by
    exp(-(1 - cos D) / r^2 + ...) of the true angle D between the direction and each texel's centre (the
    residual of the footprint after the level's blur, r, larger along the azimuth near the poles, where the
    level blurs less) times the texel's solid angle (cos of its elevation), the weights normalised: the
    spherical Gaussian itself, at the poles too (a footprint over a pole takes every azimuth of the rows it
    covers). The pyramid must be built as a panorama (:func:`pack_images` ``panorama``). Footprints reaching
    the image's size return its solid-angle mean; footprints narrower than half a texel are widened to it.
    Accuracy: module docstring. Returns NaN for a zero or non-finite direction."""
    r0 = img_first[img_id]
    nlev = img_first[img_id + 1] - r0
    H0 = img_level[r0, 1]
    W0 = img_level[r0, 2]
    h_el = math.pi / H0
    h_az = _TWO_PI / W0
    hmax = h_el if h_el > h_az else h_az
    if not (math.isfinite(dx + dy + dz + yaw_offset + sigma_rad) and dx * dx + dy * dy + dz * dz > 0.0):
        return math.nan
    if sigma_rad < 0.5 * hmax:  # narrower than half a texel: half a texel
        sigma_rad = 0.5 * hmax
    st = sigma_rad / hmax  # the footprint in level-0 texels of the larger angular size
    L, s2L = _level_for(st * st, r0, nlev, H0, W0, img_level)
    off = img_level[r0 + L, 0]
    if L == nlev - 1:
        return float(img_data[off])
    HL = img_level[r0 + L, 1]
    WL = img_level[r0 + L, 2]
    rxy = math.hypot(dx, dy)
    nrm = math.hypot(rxy, dz)
    el0 = math.atan2(dz, rxy)
    az0 = math.atan2(dy, dx) - yaw_offset
    se0 = dz / nrm
    ce0 = rxy / nrm
    s2 = sigma_rad * sigma_rad
    r_el2 = s2 - s2L * h_el * h_el
    r_az2 = s2 - s2L * (h_az * ce0) ** 2
    k_el = 1.0 / r_el2
    k_az = 0.5 / r_el2 - 0.5 / r_az2  # >= 0 when the azimuthal residual is the wider
    dmax = EWA_RADIUS * math.sqrt(max(r_el2, r_az2))
    cmax = math.cos(dmax) if dmax < math.pi else -2.0
    d_el = math.pi / HL
    d_az = _TWO_PI / WL
    j_lo = max(0, int(math.ceil((_HALF_PI - (el0 + dmax)) / d_el - 0.5)))
    j_hi = min(HL - 1, int(math.floor((_HALF_PI - (el0 - dmax)) / d_el - 0.5)))
    sd, cd = fsincos(d_az)
    sde, cde = fsincos(d_el)
    # the column nearest az0 (the same in every row) and its angle from az0
    ic = int(math.floor((az0 + math.pi) / d_az))
    sc0, cc0 = fsincos(-math.pi + (ic + 0.5) * d_az - az0)
    ic %= WL
    se, ce = fsincos(_HALF_PI - (j_lo + 0.5) * d_el)  # row j_lo's elevation, then stepped down
    sw = 0.0
    swv = 0.0
    for j in range(j_lo, j_hi + 1):
        a = se0 * se
        b = ce0 * ce
        base = off + j * WL
        rw = 0.0
        rwv = 0.0
        # from the centre column outwards, to the right (c, s, i) and to the left (cl, sl, il) together, each
        # while within dmax of the direction, at most the whole row
        c = cc0
        s = sc0
        i = ic
        cl = cc0 * cd + sc0 * sd
        sl = sc0 * cd - cc0 * sd
        il = ic - 1 if ic > 0 else WL - 1
        n = WL
        go_r = True
        go_l = True
        while go_r or go_l:
            if go_r:
                cosd = a + b * c
                if cosd < cmax or n == 0:
                    go_r = False
                else:
                    xi = ce * s
                    w = _exp_weight((cosd - 1.0) * k_el + xi * xi * k_az)
                    rwv += w * img_data[base + i]
                    rw += w
                    c, s = c * cd - s * sd, s * cd + c * sd
                    i += 1
                    if i == WL:
                        i = 0
                    n -= 1
            if go_l:
                cosd = a + b * cl
                if cosd < cmax or n == 0:
                    go_l = False
                else:
                    xi = ce * sl
                    w = _exp_weight((cosd - 1.0) * k_el + xi * xi * k_az)
                    rwv += w * img_data[base + il]
                    rw += w
                    cl, sl = cl * cd + sl * sd, sl * cd - cl * sd
                    il -= 1
                    if il < 0:
                        il = WL - 1
                    n -= 1
        sw += rw * ce
        swv += rwv * ce
        se, ce = se * cde - ce * sde, ce * cde + se * sde
    if sw <= 0.0:
        return float(img_data[img_level[r0 + nlev - 1, 0]])
    return swv / sw


def panorama_sample_reference(image: np.ndarray, d, yaw_offset: float, sigma_rad: float) -> float:
    """The von Mises-Fisher average (concentration 1 / sigma_rad^2) of an equirectangular image (H, W) over
    the sphere about the unit direction d (3,), every level-0 texel weighted by exp((cos D - 1) / sigma^2) and
    its solid angle: the brute-force numpy counterpart of :func:`panorama_sample` (float)."""
    img = np.asarray(image, dtype=float)
    H, W = img.shape
    d = np.asarray(d, dtype=float) / np.linalg.norm(d)
    el = 0.5 * np.pi - (np.arange(H) + 0.5) * np.pi / H
    az = -np.pi + (np.arange(W) + 0.5) * 2 * np.pi / W + yaw_offset
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    cosd = ce * np.cos(az)[None, :] * d[0] + ce * np.sin(az)[None, :] * d[1] + se * d[2]
    w = np.exp((cosd - 1.0) / sigma_rad**2) * ce
    return float(np.sum(w * img) / np.sum(w))


#: Gauss-Legendre nodes and weights on [-1, 1] per half-period piece of _checker_conditional's integral
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
#: room for _checker_conditional's breakpoints (at most 72 + 78 + 7 + 1)
_N_BREAKS = 160


@njit(**KERNEL)
def _checker_conditional(x, y, sx, sy, rho):
    """The checkerboard at (x, y) (periods) blurred by the Gaussian of stds sx >= sy and correlation rho:
    E[sq(X) sq(Y)] = E_X[sq(X) E[sq(Y) | X]], Y | X normal with mean y + rho sy (X - x) / sx and std
    sy sqrt(1 - rho^2) (its square wave filtered in closed form, :func:`square_wave_filtered`), the outer
    integral by Gauss-Legendre over the pieces of +-6 sx about x between sq(X)'s edges, the places where the
    conditional mean crosses an edge of sq(Y), and every 1.5 sx."""
    q = sy * math.sqrt(max(0.0, 1.0 - rho * rho))
    lo = x - 6.0 * sx
    hi = x + 6.0 * sx
    g = rho * sy / sx  # dY_mean / dX
    nb = 0
    brk = stack_f64(_N_BREAKS)  # on the stack: a kernel allocates nothing (guf.kernels)
    brk[nb] = lo
    nb += 1
    k = math.floor(2.0 * lo) + 1
    while 0.5 * k < hi and nb < 72:
        brk[nb] = 0.5 * k
        nb += 1
        k += 1
    if abs(g) > 1e-12:
        y0 = y + g * (lo - x)
        y1 = y + g * (hi - x)
        ya, yb = min(y0, y1), max(y0, y1)
        k = math.floor(2.0 * ya) + 1
        while 0.5 * k < yb and nb < 150:
            brk[nb] = x + (0.5 * k - y) / g
            nb += 1
            k += 1
    for zz in range(-3, 4):  # the Gaussian itself in pieces of 1.5 std (8 nodes each: ~1e-9)
        brk[nb] = x + 1.5 * zz * sx
        nb += 1
    brk[nb] = hi
    nb += 1
    # sorted in place (insertion: a few dozen breakpoints, most already in order)
    for p in range(1, nb):
        v = brk[p]
        j = p - 1
        while j >= 0 and brk[j] > v:
            brk[j + 1] = brk[j]
            j -= 1
        brk[j + 1] = v
    pts = brk
    tot = 0.0
    for p in range(nb - 1):
        a = pts[p]
        b = pts[p + 1]
        if b <= a:
            continue
        half = 0.5 * (b - a)
        mid = 0.5 * (a + b)
        sgn = 1.0 if (mid - math.floor(mid)) < 0.5 else -1.0
        acc = 0.0
        for j in range(_GL_X.shape[0]):
            X = mid + half * _GL_X[j]
            z = (X - x) / sx
            acc += _GL_W[j] * math.exp(-0.5 * z * z) * square_wave_filtered(y + g * (X - x), q)
        tot += sgn * half * acc
    return tot / (sx * math.sqrt(2.0 * math.pi))


#: the Mehler series of the checker (``_checker_mehler``): used where the footprint's correlation in the checker's
#: axes is at most MEHLER_RHO and its larger std at most MEHLER_SMAX periods (beyond, the Fourier series is cheap);
#: summed until the bound on the rest falls below MEHLER_TOL (amplitude 1); at most MEHLER_TERMS terms
MEHLER_RHO, MEHLER_SMAX, MEHLER_TOL, MEHLER_TERMS = 0.6, 0.2, 1e-6, 48
_MEHLER_BUF = 49  # MEHLER_TERMS + 1: a literal for the stack buffers
_MEHLER_EDGES = 8  # the most edges within 8.5 MEHLER_SMAX of a point (two a period)
#: 1.0865 / sqrt(2 pi) times a step of 2: the bound on |step He_m(z) phi(z)| / sqrt(m!) exp(-z^2 / 4) (Cramer)
_HERMITE_BOUND = 2.0 * 1.0865 / math.sqrt(2.0 * math.pi)


@njit(inline="always", **KERNEL)
def _edge_weights(x, s, Z, Q):
    """The square wave's edges within 8.5 s of x: their z = (x - e) / s into Z, their step (+-2) times phi(z) into
    Q; returns (count, B), B = _HERMITE_BOUND times the sum of exp(-z^2 / 4) (so that the edges' sum of
    step He_m(z) phi(z) is at most B sqrt(m!) in size, Cramer's bound). Edges beyond 8.5 s are left out (their
    share of any term below 2e-8 of its bound)."""
    u = x - math.floor(x)
    w = 8.5 * s
    k0 = int(math.ceil(2.0 * (u - w)))
    k1 = int(math.floor(2.0 * (u + w)))
    inv = 1.0 / s
    bound = 0.0
    m = 0
    for k in range(k0, min(k1, k0 + _MEHLER_EDGES - 1) + 1):  # (at most _MEHLER_EDGES for s <= MEHLER_SMAX)
        z = (u - 0.5 * k) * inv
        q = math.exp(-0.25 * z * z)
        bound += q
        Z[m] = z
        Q[m] = (2.0 if (k & 1) == 0 else -2.0) * q * q * 0.3989422804014327
        m += 1
    return m, _HERMITE_BOUND * bound


@njit(inline="always", **KERNEL)
def _edge_hermite(Z, Q, m, n_terms, D):
    """D[n] (n = 1 .. n_terms) = the sum over the m edges (:func:`_edge_weights`) of step He_{n-1}(z) phi(z): up
    to the sign (-1)^(n-1), s^n times the n-th derivative of the filtered square wave."""
    for n in range(n_terms + 1):
        D[n] = 0.0
    for j in range(m):
        z = Z[j]
        ph = Q[j]
        h0 = 1.0
        h1 = z
        D[1] += ph
        if n_terms >= 2:
            D[2] += ph * z
        for n in range(3, n_terms + 1):
            h2 = z * h1 - (n - 2) * h0  # He_{n-1} = z He_{n-2} - (n - 2) He_{n-3}
            D[n] += ph * h2
            h0 = h1
            h1 = h2


@njit(**KERNEL)
def _checker_mehler(x, y, sa, sc, rho):
    """The checkerboard sq(x) sq(y) blurred by the Gaussian of stds sa, sc (periods, <= MEHLER_SMAX) and
    correlation rho (|rho| < 1) by Mehler's expansion: E[sq(X) sq(Y)] = sum over n of rho^n / n! (sa^n S_x^(n))
    (sc^n S_y^(n)), S the filtered square waves (:func:`square_wave_filtered`) and S^(n) their derivatives (sums
    over the edges of Hermite functions). Term n is at most |rho|^n / n Bx By in size (:func:`_edge_weights`), so
    the series stops at the first n whose geometric tail of that bound is below MEHLER_TOL."""
    out = square_wave_filtered(x, sa) * square_wave_filtered(y, sc)
    ar = abs(rho)
    if ar < 1e-300:
        return out
    Zx = stack_f64(_MEHLER_EDGES)
    Qx = stack_f64(_MEHLER_EDGES)
    Zy = stack_f64(_MEHLER_EDGES)
    Qy = stack_f64(_MEHLER_EDGES)
    mx, Bx = _edge_weights(x, sa, Zx, Qx)
    my, By = _edge_weights(y, sc, Zy, Qy)
    c = Bx * By / (1.0 - ar)
    n_terms = 1
    r = ar * ar
    while n_terms < MEHLER_TERMS and c * r / (n_terms + 1) >= MEHLER_TOL:
        n_terms += 1
        r *= ar
    Dx = stack_f64(_MEHLER_BUF)
    Dy = stack_f64(_MEHLER_BUF)
    _edge_hermite(Zx, Qx, mx, n_terms, Dx)
    _edge_hermite(Zy, Qy, my, n_terms, Dy)
    r = 1.0
    fact = 1.0
    for n in range(1, n_terms + 1):
        r *= rho
        fact *= n
        out += r / fact * Dx[n] * Dy[n]
    return out


@njit(**KERNEL)
def checker_filtered_cov(x, y, a, b, c):
    """The +-1 checkerboard sq(x) sq(y) (periods; sq of :func:`square_wave_filtered`) convolved with the Gaussian
    of covariance [[a, b], [b, c]] (periods^2) at (x, y): far from every edge (6 marginal std) the square's sign;
    near edges of one direction only, that direction's filtered square wave; near a corner, Mehler's series
    (``_checker_mehler``, to 1e-6) where the footprint is at most MEHLER_SMAX periods and its correlation in the
    checker's axes at most MEHLER_RHO, else the cheaper by estimate of the Fourier series of ``_checker_fourier`` (exact: its cut is exp(-13)) and the integral of
    ``_checker_conditional`` (or the product of the filtered square waves, uncorrelated). Measured against the
    series at 3000 random points and footprints a regime (major std; amplitude 1): 2e-7 at 0.003-0.03 period and
    aspect to 1:10, 4e-5 at 0.03-0.3 period and aspect to 1:20, 2e-3 at aspect 1:20-1:100, 4e-3 at 0.1-10 periods
    and aspect 1:100-1:1000 (the conditional integral's, where the series would need thousands of terms)."""
    sa = math.sqrt(max(a, 0.0))
    sc = math.sqrt(max(c, 0.0))
    # far (> 6 marginal std) from every edge: the footprint lies in one square (its mass across < 1e-9)
    ex = abs(x - math.floor(2.0 * x + 0.5) * 0.5)
    ey = abs(y - math.floor(2.0 * y + 0.5) * 0.5)
    near_x = ex <= 6.0 * sa
    near_y = ey <= 6.0 * sc
    if not near_x and not near_y:
        return (1.0 if x - math.floor(x) < 0.5 else -1.0) * (1.0 if y - math.floor(y) < 0.5 else -1.0)
    # near one edge only: the other factor is constant over the footprint (exact)
    if not near_y:
        return square_wave_filtered(x, sa) * (1.0 if y - math.floor(y) < 0.5 else -1.0)
    if not near_x:
        return (1.0 if x - math.floor(x) < 0.5 else -1.0) * square_wave_filtered(y, sc)
    # a footprint smaller than a fifth of a period and not strongly correlated in the checker's axes: Mehler's
    # series (a few hundred ns; the Fourier series and the conditional integral took 1.7 and 5.7 us here)
    if sa > 0.0 and sc > 0.0 and max(sa, sc) <= MEHLER_SMAX and abs(b) <= MEHLER_RHO * sa * sc:
        return _checker_mehler(x, y, sa, sc, b / (sa * sc))
    det = a * c - b * b
    # the cheaper of two exact sums: the Fourier series, ~ pi T / (4 sqrt(det)) terms above exp(-2 pi^2 T) in
    # ~ sqrt(T c / det) runs along n (a few ns a term by recurrence, ~60 ns to start a run), cheap unless the
    # footprint is small in area; and the conditional integral, 8 nodes (~40 ns each) on each piece between
    # breakpoints (every half period of x and of the conditional mean over +-6 std, and 8 more), whose pieces
    # grow with the footprint's length
    if det > 0.0:
        T = _FOURIER_CUT / (2.0 * math.pi * math.pi)
        series = 60.0 * math.sqrt(T * max(a, c) / det) + 4.0 * T / math.sqrt(det)
        pieces = 24.0 * (max(sa, sc) + abs(b) / max(min(sa, sc), 1e-300)) + 8.0
        if series < 320.0 * pieces:
            return _checker_fourier(x, y, a, b, c)
    rho = b / (sa * sc) if sa > 0.0 and sc > 0.0 else 0.0
    if abs(rho) < 1e-3 or sa < 1e-12 or sc < 1e-12:
        return square_wave_filtered(x, sa) * square_wave_filtered(y, sc)
    rho = min(1.0, max(-1.0, rho))
    if sa >= sc:
        return _checker_conditional(x, y, sa, sc, rho)
    return _checker_conditional(y, x, sc, sa, rho)


#: _checker_fourier keeps the terms with 2 pi^2 k^T C k below this (exp(-13) ~ 2e-6 of the term's weight)
_FOURIER_CUT = 13.0


@njit(**KERNEL)
def _checker_fourier(x, y, a, b, c):
    """The checkerboard's Fourier series sum over odd m, n > 0 of (16 / (pi^2 m n)) sin(2 pi m x) sin(2 pi n y),
    each term blurred by the Gaussian of covariance [[a, b], [b, c]] (periods^2): the terms (m, -+n) whose
    exponent 2 pi^2 (m^2 a -+ 2 m n b + n^2 c) is below _FOURIER_CUT, found per m from the quadratic in n (so a
    long, thin, oblique footprint keeps the few terms along it)."""
    tp2 = 2.0 * math.pi * math.pi
    T = _FOURIER_CUT / tp2
    det = a * c - b * b
    tpi = 2.0 * math.pi
    if c <= 0.0 or det <= 0.0:
        return square_wave_filtered(x, math.sqrt(max(a, 0.0))) * square_wave_filtered(y, math.sqrt(max(c, 0.0)))
    m_max = math.sqrt(T * c / det)
    out = 0.0
    m = 1
    while m <= m_max:
        rest = T - m * m * det / c  # q(n) = c (n - n0)^2 + m^2 det / c <= T
        if rest > 0.0:
            w = math.sqrt(rest / c)
            for k in range(2):
                sgn = -1.0 if k == 0 else 1.0
                # the term cos(2 pi (m x + sgn n y)) has q = m^2 a + 2 sgn m n b + n^2 c, least at n0
                n0 = -sgn * m * b / c
                lo = max(1, int(math.ceil(n0 - w)))
                if lo % 2 == 0:
                    lo += 1
                # along n (steps of 2) by recurrences: the phase turns by 4 pi sgn y, the Gaussian's ratio
                # exp(-2 pi^2 (q(n + 2) - q(n))) shrinks by exp(-16 pi^2 c) a step
                n = lo
                q = m * m * a + 2.0 * sgn * m * n * b + n * n * c
                e = math.exp(-tp2 * q)
                r = math.exp(-tp2 * (4.0 * sgn * m * b + 4.0 * c * (n + 1)))
                rr = math.exp(-tp2 * 8.0 * c)
                th = tpi * (m * x + sgn * n * y)
                cs, sn = math.cos(th), math.sin(th)
                cd, sd = math.cos(2.0 * tpi * sgn * y), math.sin(2.0 * tpi * sgn * y)
                gm = -sgn * 8.0 / (math.pi * math.pi * m)
                while n <= n0 + w:
                    # sin A sin B = (cos(A - B) - cos(A + B)) / 2: (m, -n) enters with +, (m, +n) with -
                    out += gm / n * e * cs
                    e *= r
                    r *= rr
                    cs, sn = cs * cd - sn * sd, sn * cd + cs * sd
                    n += 2
        m += 2
    return out
