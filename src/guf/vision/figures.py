"""The paper's Fig. 4: the scene as a camera at the fly's position sees it, and the receptor image."""

from __future__ import annotations

import numpy as np

from guf.vision.eye import Eye
from guf.vision.render import Renderer, luminance_reference
from guf.vision.scene import Scene


def equirect_directions_E(n_lon: int, n_lat: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel-centre directions (n_lat, n_lon, 3) in the eye frame; azimuth (+ left) and elevation (rad)."""
    lon = np.linspace(np.pi, -np.pi, n_lon, endpoint=False) - np.pi / n_lon  # left of the image = +y (left)
    lat = np.linspace(np.pi / 2, -np.pi / 2, n_lat, endpoint=False) - np.pi / (2 * n_lat)
    LON, LAT = np.meshgrid(lon, lat)
    d = np.stack([np.cos(LAT) * np.cos(LON), np.cos(LAT) * np.sin(LON), np.sin(LAT)], -1)
    return d, lon, lat


def camera_image(scene: Scene, p_W_mm, R_WE, n_lon: int = 720, n_lat: int = 360, pixel_blur: bool = True) -> np.ndarray:
    """Equirectangular luminance image (n_lat, n_lon) seen from p_W_mm, pre-filtered at the pixel size
    (so distant texture is grey rather than aliased)."""
    d, _, _ = equirect_directions_E(n_lon, n_lat)
    dW = d.reshape(-1, 3) @ np.asarray(R_WE, float).T
    s = (np.pi / n_lat) * 0.5 if pixel_blur else 0.0
    return luminance_reference(scene.arrays(), np.asarray(p_W_mm, float), dW, s).reshape(n_lat, n_lon)


def world_camera_image(renderer, p_W_mm, R_WE, n_lon: int = 720, n_lat: int = 360, time_ms: float = 0.0) -> np.ndarray:
    """Equirectangular luminance image (n_lat, n_lon) of a world seen from p_W_mm with the eye's attitude R_WE,
    pre-filtered at the pixel size: ``renderer`` a guf.vision.world.render.WorldRenderer."""
    d, _, _ = equirect_directions_E(n_lon, n_lat)
    dW = d.reshape(-1, 3) @ np.asarray(R_WE, float).T
    return renderer.luminance(p_W_mm, dW, (np.pi / n_lat) * 0.5, time_ms).reshape(n_lat, n_lon)


def world_fig4(eye: Eye, world, p_W_mm, R_WE, path, title: str = "", formats=None, time_ms: float = 0.0):
    """:func:`fig4` of a world (guf.vision.world.spec.World): the camera view and the receptor values (rendered
    by guf.vision.world.render.WorldRenderer). Returns the receptor values (n_receptors,)."""
    from guf.plots import style
    from guf.vision.world.render import WorldRenderer

    ren = WorldRenderer(eye, world)
    values = ren.render(p_W_mm, R_WE, time_ms)
    img = world_camera_image(ren, p_W_mm, R_WE, time_ms=time_ms)
    with style():
        return _fig4(eye, None, p_W_mm, R_WE, path, values, title, formats, img)


def fig4(eye: Eye, scene: Scene, p_W_mm, R_WE, path, values=None, title: str = "", formats=None) -> np.ndarray:
    """Write Fig. 4 to ``path`` (its suffix names the format; with ``formats``, e.g. ("png", "pdf"), each of
    those beside it: guf.plots.save): top, the camera view (equirectangular); bottom, the receptor values
    drawn as facets (nearest-receptor cells) on the same map. ``p_W_mm`` (3,): the eye's position in the world
    (mm); ``R_WE`` (3, 3): the eye frame's rotation into the world; ``values`` (n_receptors,): the receptor
    values to draw (default: rendered here). Returns the receptor values (n_receptors,)."""
    from guf.plots import style

    with style():
        return _fig4(eye, scene, p_W_mm, R_WE, path, values, title, formats)


def _fig4(eye, scene, p_W_mm, R_WE, path, values, title, formats, img=None):
    """:func:`fig4`'s drawing, inside guf's figure style (img: the camera image, default the scene's)."""
    from guf.plots import figure, save
    from scipy.spatial import cKDTree

    values = Renderer.of(eye, scene).render(p_W_mm, R_WE) if values is None else values
    img = camera_image(scene, p_W_mm, R_WE) if img is None else img
    d, lon, lat = equirect_directions_E(720, 360)
    _, nearest = cKDTree(eye.directions_E).query(d.reshape(-1, 3))
    facets = np.asarray(values)[nearest].reshape(d.shape[:2])
    fig, ax = figure(2, 1, width=6.5, height=6.8)
    ext = (180, -180, -90, 90)
    lo, hi = float(min(img.min(), facets.min())), float(max(img.max(), facets.max()))
    for a, im, t in ((ax[0, 0], img, "scene from the fly's position (equirectangular)"),
                     (ax[1, 0], facets, f"through the receptors: {eye.n_receptors} facets, "
                                        f"acceptance {eye.acceptance_deg:.2f} deg FWHM")):
        a.imshow(im, cmap="gray", vmin=lo, vmax=hi, extent=ext, aspect="equal", interpolation="nearest")
        a.set_xlabel("azimuth (deg, + left)")
        a.set_ylabel("elevation (deg)")
        a.set_xticks(np.arange(-180, 181, 45))
        a.set_yticks(np.arange(-90, 91, 45))
        a.grid(False)
        a.set_title(t)
    pE = np.asarray(eye.directions_E)
    az = np.degrees(np.arctan2(pE[:, 1], pE[:, 0]))
    el = np.degrees(np.arcsin(np.clip(pE[:, 2], -1, 1)))
    ax[1, 0].plot(az, el, ".", ms=1.0, color="tab:red", alpha=0.5)
    if title:
        fig.suptitle(title)
    save(fig, path, formats)
    return np.asarray(values)
