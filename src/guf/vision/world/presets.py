"""The arenas of the field as named worlds (issue 17): :func:`~guf.vision.world.presets.preset_world`.

Each preset is world data (guf.vision.world.spec) built by a function of keyword parameters (lengths in mm,
angles in deg). The presets that TOML can express ship as files in ``guf/vision/world/presets/`` (written
by :func:`preset_toml` with the default parameters; they compile to the same arrays as the Python preset):

* ``corridor``: the paper's corridor as the closed loop flies it (guf.vision.filters.corridor_for_vision, the
  defaults of guf.experiments.config.VISION_CORRIDOR): an infinite floor with a sinusoidal grating of
  100 mm wavelength across x, walls at y = +-50 mm with horizontal sinusoidal stripes of 40 mm, no ceiling,
  background 0.5 (Epstein et al. 2007, Fig. 4, with the wavelengths the closed loop was calibrated on). Free
  space x in +-1000 mm (a choice), the whole cross-section (y +-50 mm, z 0..200 mm: twice the width, a choice;
  the closed loop flies at 60 mm), clearance 10 mm.
* ``arena``: a cylindrical arena, radius 150 mm, 300 mm high, with 12 periods of vertical square-wave stripes
  (30 deg each seen from the centre, contrast 1) on the wall and a uniform floor and lid (the caps); the
  sizes are choices in the range of optomotor drums. ``spin_deg_s`` turns the drum (the wall's texture
  moves at radius * omega; the uniform caps look the same turning). Free space: the cylinder, clearance 10 mm.
* ``wind-tunnel``: a box tunnel 1.5 m x 0.3 m x 0.3 m (the working section of the free-flight wind tunnels of
  Fry et al. 2009 and Straw et al. 2010, as the issue cites them) with a checkerboard floor of 30 mm squares
  (contrast 1), uniform walls (0.5), a brighter ceiling (0.8) and closed ends (0.5); the check size and the
  luminances are choices. Free space: the tunnel, clearance 10 mm.
* ``landing-post``: open ground to the horizon (a checkerboard of 50 mm squares, contrast 0.3, mean 0.4) under
  a sky gradient (0.7 at the horizon, 1.0 at the zenith, 0.3 below), and a dark post in the middle: a cylinder
  of radius 10 mm, 150 mm tall, with horizontal square-wave stripes (period 20 mm, mean 0.15, contrast 0.5)
  and a dark top cap (0.1); all sizes are choices. Free space 600 x 600 x 300 mm around the post, clearance
  10 mm (the post's inside is solid).
* ``meadow``: ground of seeded 1/f noise (a 512-pixel image tiled every 1 m, RMS contrast 0.3, mean 0.35) to the
  horizon under a sky gradient, with 12 stems (vertical cylinders of radius 1.5-3 mm, 80-250 mm tall) and 5
  bushes (spheres of radius 30-80 mm, sunk to 30 % of their radius) placed by ``seed``, each textured with
  1/f noise; every number is a choice. Free space 1 x 1 x 0.3 m, clearance 10 mm.
* ``terrain-mesh``: the issue's speed-test world, "a mesh world of 10 000 triangles with an image texture": a
  seeded heightfield (2 m x 1 m, 20 mm cells, 100 x 50 cells = 10 000 triangles, relief +-40 mm from 8 random
  sinusoids of 200-1000 mm wavelength) textured with a generated 1/f noise image (512 pixels, tiled every
  500 mm, planar projection), passed as arrays, under a sky gradient; the space under it is solid. Not
  shipped as TOML (its mesh and image are arrays).
"""

from __future__ import annotations

import functools

import inspect
import math
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from guf.vision.world.spec import World, WorldError, scene_world_data, world_from_data

#: the presets: name -> one line
PRESETS = {
    "corridor": "the paper's corridor as the closed loop flies it: floor grating 100 mm, horizontal wall stripes "
                "40 mm, 100 mm wide, open along x",
    "arena": "a cylindrical arena (radius 150 mm, 300 mm high) with 12 periods of vertical square-wave stripes, "
             "floor and lid; spin_deg_s turns the drum",
    "wind-tunnel": "a 1.5 m x 0.3 m x 0.3 m box tunnel with a checkerboard floor (30 mm squares), plain walls, "
                   "ceiling and closed ends",
    "landing-post": "open checkered ground to the horizon under a sky gradient, a dark striped post (radius 10 mm, "
                    "150 mm tall) in the middle",
    "meadow": "ground of seeded 1/f noise to the horizon under a sky gradient, with stems and bushes placed by seed",
    "terrain-mesh": "a seeded heightfield mesh of 10 000 triangles with a 1/f noise image texture under a sky (the "
                    "speed-test world)",
}

#: the presets shipped as TOML files (presets/<name>.toml)
TOML_PRESETS = ("corridor", "arena", "wind-tunnel", "landing-post", "meadow")

#: free-space clearance of every preset (mm)
CLEARANCE_MM = 10.0


def _sky(horizon=0.7, zenith=1.0, below=0.3, exponent=1.0) -> dict:
    return {"kind": "sky", "horizon_luminance": horizon, "zenith_luminance": zenith, "below_luminance": below,
            "exponent": exponent}


def _free(lo, hi) -> dict:
    return {"min_mm": [float(x) for x in lo], "max_mm": [float(x) for x in hi], "clearance_mm": CLEARANCE_MM}


def corridor(width_mm: float = 100.0, floor_wavelength_mm: float = 100.0, wall_wavelength_mm: float = 40.0,
             half_length_mm: float = 1000.0, height_mm: float = 200.0) -> dict:
    """The paper's corridor as the closed loop flies it (guf.vision.filters.corridor_for_vision's scene through
    world_from_scene): widths and wavelengths in mm; free space x in +-half_length_mm, y across the width,
    z 0..height_mm."""
    from guf.vision.filters import corridor_for_vision

    sc = corridor_for_vision(width_mm=width_mm, floor_wavelength_mm=floor_wavelength_mm,
                             wall_wavelength_mm=wall_wavelength_mm)
    return scene_world_data(sc, free_space=_free((-half_length_mm, -width_mm / 2, 0.0),
                                                 (half_length_mm, width_mm / 2, height_mm)),
                            name="corridor", description=PRESETS["corridor"] + " (Epstein et al. 2007, Fig. 4)")


def arena(radius_mm: float = 150.0, height_mm: float = 300.0, n_periods: int = 12, contrast: float = 1.0,
          mean_luminance: float = 0.5, spin_deg_s: float = 0.0) -> dict:
    """A cylindrical arena centred on the origin from z = 0 to height_mm (mm): n_periods square-wave stripe
    periods round the wall, a uniform floor and lid (the caps); spin_deg_s turns it about z (deg/s)."""
    if isinstance(n_periods, bool) or not isinstance(n_periods, (int, np.integer)) or n_periods < 1:
        raise WorldError(f"arena n_periods must be a positive integer, got {n_periods!r}")
    wall = {"kind": "cylinder", "name": "arena wall", "base_mm": [0.0, 0.0, 0.0], "axis": [0.0, 0.0, 1.0],
            "u_axis": [1.0, 0.0, 0.0], "radius_mm": float(radius_mm), "height_mm": float(height_mm), "caps": True,
            "solid": "outside", "texture": "stripes", "cap_texture": "floor"}
    if spin_deg_s:
        wall["motion"] = {"spin_deg_s": float(spin_deg_s)}
    return {"world": {"name": "arena", "description": PRESETS["arena"],
                      "background": {"kind": "uniform", "luminance": float(mean_luminance)},
                      "free_space": _free((-radius_mm, -radius_mm, 0.0), (radius_mm, radius_mm, height_mm))},
            "textures": {"stripes": {"kind": "square", "period_mm": 2 * math.pi * radius_mm / int(n_periods),
                                     "angle_deg": 0.0, "contrast": float(contrast),
                                     "mean_luminance": float(mean_luminance)},
                         "floor": {"kind": "uniform", "mean_luminance": float(mean_luminance)}},
            "objects": [wall]}


def wind_tunnel(length_mm: float = 1500.0, width_mm: float = 300.0, height_mm: float = 300.0,
                check_mm: float = 30.0, contrast: float = 1.0) -> dict:
    """A box tunnel along x (mm), floor at z = 0, with a checkerboard floor of squares check_mm (mm)."""
    return {"world": {"name": "wind-tunnel", "description": PRESETS["wind-tunnel"] + " (after Fry et al. 2009, "
                      "Straw et al. 2010)",
                      "background": {"kind": "uniform", "luminance": 0.5},
                      "free_space": _free((-length_mm / 2, -width_mm / 2, 0.0),
                                          (length_mm / 2, width_mm / 2, height_mm))},
            "textures": {"walls": {"kind": "uniform", "mean_luminance": 0.5},
                         "floor": {"kind": "checker", "size_mm": 2.0 * check_mm, "contrast": float(contrast),
                                   "mean_luminance": 0.5},
                         "ceiling": {"kind": "uniform", "mean_luminance": 0.8}},
            "objects": [{"kind": "box", "name": "tunnel", "centre_mm": [0.0, 0.0, height_mm / 2],
                         "size_mm": [float(length_mm), float(width_mm), float(height_mm)], "solid": "outside",
                         "texture": "walls", "faces": {"bottom": "floor", "top": "ceiling"}}]}


def landing_post(post_radius_mm: float = 10.0, post_height_mm: float = 150.0, field_mm: float = 600.0,
                 height_mm: float = 300.0) -> dict:
    """Open checkered ground at z = 0 under a sky, a dark striped post at the origin (mm); free space a
    field_mm square, height_mm high, round the post."""
    h = field_mm / 2
    return {"world": {"name": "landing-post", "description": PRESETS["landing-post"],
                      "background": _sky(), "free_space": _free((-h, -h, 0.0), (h, h, height_mm))},
            "textures": {"ground": {"kind": "checker", "size_mm": 100.0, "contrast": 0.3, "mean_luminance": 0.4},
                         "post": {"kind": "square", "period_mm": 20.0, "angle_deg": 90.0, "contrast": 0.5,
                                  "mean_luminance": 0.15},
                         "post top": {"kind": "uniform", "mean_luminance": 0.1}},
            "objects": [{"kind": "ground", "name": "ground", "height_mm": 0.0, "texture": "ground"},
                        {"kind": "cylinder", "name": "post", "base_mm": [0.0, 0.0, 0.0], "axis": [0.0, 0.0, 1.0],
                         "radius_mm": float(post_radius_mm), "height_mm": float(post_height_mm), "caps": "top",
                         "solid": "inside", "texture": "post", "cap_texture": "post top"}]}


def meadow(seed: int = 0, n_stems: int = 12, n_bushes: int = 5, field_mm: float = 1000.0,
           height_mm: float = 300.0) -> dict:
    """1/f-noise ground at z = 0 under a sky, n_stems stems and n_bushes bushes placed by ``seed`` in a field_mm
    square (mm), away from the origin; free space the square, height_mm high."""
    for nm, v in (("seed", seed), ("n_stems", n_stems), ("n_bushes", n_bushes)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise WorldError(f"meadow {nm} must be a non-negative integer, got {v!r}")
    rng = np.random.default_rng(seed)
    h = field_mm / 2

    def spot(r_min):
        while True:
            x, y = rng.uniform(-0.9 * h, 0.9 * h, 2)
            if math.hypot(x, y) > r_min:
                return round(float(x), 1), round(float(y), 1)

    objects = [{"kind": "ground", "name": "ground", "height_mm": 0.0, "texture": "ground"}]
    for k in range(int(n_stems)):
        x, y = spot(60.0)
        objects.append({"kind": "cylinder", "name": f"stem {k + 1}", "base_mm": [x, y, 0.0],
                        "radius_mm": round(float(rng.uniform(1.5, 3.0)), 2),
                        "height_mm": round(float(rng.uniform(80.0, 250.0)), 1), "caps": "top", "solid": "inside",
                        "texture": "stem"})
    for k in range(int(n_bushes)):
        x, y = spot(150.0)
        r = round(float(rng.uniform(30.0, 80.0)), 1)
        objects.append({"kind": "sphere", "name": f"bush {k + 1}", "centre_mm": [x, y, round(0.3 * r, 2)],
                        "radius_mm": r, "texture": "bush"})
    return {"world": {"name": "meadow", "description": PRESETS["meadow"] + f" (seed {int(seed)})",
                      "background": _sky(horizon=0.75, zenith=1.0, below=0.35),
                      "free_space": _free((-h, -h, 0.0), (h, h, height_mm))},
            "textures": {"ground": {"kind": "noise", "seed": int(seed), "exponent": 1.0, "contrast_rms": 0.3,
                                    "mean_luminance": 0.35, "period_mm": 1000.0, "size_px": 512},
                         "stem": {"kind": "noise", "seed": int(seed) + 1, "exponent": 1.0, "contrast_rms": 0.3,
                                  "mean_luminance": 0.25, "period_mm": 100.0, "size_px": 128},
                         "bush": {"kind": "noise", "seed": int(seed) + 2, "exponent": 1.0, "contrast_rms": 0.3,
                                  "mean_luminance": 0.3, "period_mm": 200.0, "size_px": 256}},
            "objects": objects}


def heightfield(seed: int = 0, nx: int = 100, ny: int = 50, cell_mm: float = 20.0,
                relief_mm: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """A seeded heightfield mesh: vertices (V, 3) mm on an (nx + 1) x (ny + 1) grid of cell_mm centred on the
    origin, heights the sum of 8 random sinusoids (wavelengths 200-1000 mm) scaled to +-relief_mm, and faces
    (2 nx ny, 3) (two triangles per cell)."""
    rng = np.random.default_rng(seed)
    x = (np.arange(nx + 1) - nx / 2) * cell_mm
    y = (np.arange(ny + 1) - ny / 2) * cell_mm
    X, Y = np.meshgrid(x, y, indexing="ij")
    lam = rng.uniform(200.0, 1000.0, 8)
    ang = rng.uniform(0.0, 2 * math.pi, 8)
    ph = rng.uniform(0.0, 2 * math.pi, 8)
    amp = rng.uniform(0.5, 1.0, 8)
    k = 2 * math.pi / lam
    Z = sum(a * np.cos(kk * (np.cos(t) * X + np.sin(t) * Y) + p) for a, kk, t, p in zip(amp, k, ang, ph))
    Z = relief_mm * Z / amp.sum()
    V = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return V, F


def terrain_mesh(seed: int = 0, nx: int = 100, ny: int = 50, cell_mm: float = 20.0, relief_mm: float = 40.0,
                 image_px: int = 512, tile_mm: float = 500.0) -> dict:
    """The speed-test world: :func:`heightfield` (2 nx ny triangles) with a 1/f noise image (image_px pixels,
    tiled every tile_mm, planar projection: u = x, v = y) passed as arrays, the space under it solid, a sky."""
    from guf.vision.world.textures import noise_image

    V, F = heightfield(seed, nx, ny, cell_mm, relief_mm)
    img = noise_image(int(seed), size_px=int(image_px))
    hx, hy = nx * cell_mm / 2 - 100.0, ny * cell_mm / 2 - 100.0
    return {"world": {"name": "terrain-mesh", "description": PRESETS["terrain-mesh"] + f" (seed {int(seed)})",
                      "background": _sky(), "free_space": _free((-hx, -hy, -relief_mm), (hx, hy, 300.0))},
            "objects": [{"kind": "mesh", "name": "terrain", "vertices_mm": V, "faces": F, "uv": "project",
                         "project_axis": "z", "solid": "below",
                         "texture": {"kind": "image", "array": img, "size_u_mm": float(tile_mm),
                                     "size_v_mm": float(tile_mm)}}]}


_BUILDERS = {"corridor": corridor, "arena": arena, "wind-tunnel": wind_tunnel, "landing-post": landing_post,
             "meadow": meadow, "terrain-mesh": terrain_mesh}


def _builder(name: str):
    try:
        return _BUILDERS[name]
    except (KeyError, TypeError):
        raise WorldError(f"unknown world preset {name!r}: choose one of {', '.join(PRESETS)}") from None


def preset_data(name: str, **params) -> dict:
    """The world data of preset ``name`` with its builder's keyword ``params`` (lengths mm, angles deg);
    WorldError for an unknown name (listing the choices) or an unknown or ill-typed parameter."""
    build = _builder(name)
    sig = inspect.signature(build)
    for k, v in params.items():
        p = sig.parameters.get(k)
        if p is None:
            raise WorldError(f"world preset {name!r} has no parameter {k!r} (its parameters: "
                             f"{', '.join(sig.parameters)})")
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            raise WorldError(f"world preset {name!r}: {k} takes a finite number, got {v!r}")
        if isinstance(p.default, int) and not float(v).is_integer():
            raise WorldError(f"world preset {name!r}: {k} takes an integer, got {v!r}")
        if isinstance(p.default, int):
            params[k] = int(v)
    return build(**params)


def preset_world(name: str, **params) -> World:
    """The preset world ``name`` (one of :data:`PRESETS`) with keyword parameters of its builder (lengths in mm,
    angles in deg, e.g. ``preset_world("arena", spin_deg_s=90)``), validated and loaded."""
    data = preset_data(name, **params)
    return world_from_data(data, source=f"world preset {name!r}", base_dir=preset_folder())


def preset_folder() -> Path:
    """The folder of the shipped preset TOML files (guf/vision/world/presets)."""
    return Path(str(resources.files("guf.vision.world") / "presets"))


def preset_file(name: str) -> Path | None:
    """The shipped TOML file of preset ``name`` (None for a preset TOML cannot express: terrain-mesh)."""
    _builder(name)
    return preset_folder() / f"{name}.toml" if name in TOML_PRESETS else None


def preset_toml(name: str) -> str:
    """The TOML text of preset ``name`` with its default parameters (what presets/<name>.toml holds), written by
    tomli-w under a comment header; WorldError for a preset that holds arrays (terrain-mesh)."""
    import tomli_w

    if name not in TOML_PRESETS:
        _builder(name)
        raise WorldError(f"world preset {name!r} holds arrays (a mesh, an image) that TOML cannot express")
    data = preset_data(name)
    head = (f"# The world preset {name!r} of guf (guf.vision.world.presets.{_BUILDERS[name].__name__}, default "
            f"parameters).\n# {PRESETS[name]}\n# Check an edited copy: guf config check FILE.toml. Lengths in mm, "
            f"angles in deg, luminance relative.\n\n")
    text = _numbers_on_one_line(tomli_w.dumps(data))
    assert tomllib.loads(text) == data, "the one-line layout changed a value"
    return head + text


_NUMBER_ARRAY = re.compile(r"\[\n((?:[ \t]+[-+0-9.eE]+|[ \t]+[-+]?(?:inf|nan)),\n)+[ \t]*\]")


def _numbers_on_one_line(text: str) -> str:
    """tomli-w's text with each array of plain numbers on one line ([0.0, 0.0, 1.0])."""
    def join(m):
        items = [x.strip().removesuffix(",") for x in m.group(0)[1:-1].strip().splitlines()]
        return "[" + ", ".join(items) + "]"

    return _NUMBER_ARRAY.sub(join, text)


def world_of(name_or_path) -> World:
    """A world by a preset's name (:data:`PRESETS`) or a world file's path (TOML, guf.vision.world.spec.load_world);
    a WorldError naming the problem otherwise. Loaded worlds are kept per (path, modification time)."""
    from pathlib import Path

    from guf.vision.world.spec import WorldError, load_world

    ref = str(name_or_path)
    if ref in PRESETS:
        return _preset_cached(ref)
    path = Path(ref)
    if path.suffix.lower() == ".toml" or path.exists():
        try:
            stamp = path.stat().st_mtime_ns
        except OSError:
            return load_world(path)  # names the missing file
        return _file_cached(str(path.resolve()), stamp)
    raise WorldError(f"world {ref!r} is neither a preset ({', '.join(PRESETS)}) nor a world file (.toml)")


@functools.lru_cache(maxsize=16)
def _preset_cached(name: str) -> World:
    return preset_world(name)


@functools.lru_cache(maxsize=16)
def _file_cached(path: str, stamp: int) -> World:
    from guf.vision.world.spec import load_world

    return load_world(path)
