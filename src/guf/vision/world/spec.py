"""Worlds as data: a typed, validated description of a world (TOML at the edge) and its compiled arrays.

A world file (TOML; lengths in mm, angles in deg, times in s at this edge, luminance relative 0..1)::

    [world]
    name = "landing-post"
    description = "a dark post in an open field"
    background = { kind = "sky", horizon_luminance = 0.7, zenith_luminance = 1.0, below_luminance = 0.3 }
    free_space = { min_mm = [-300, -300, 0], max_mm = [300, 300, 300], clearance_mm = 10 }

    [textures.ground]
    kind = "checker"
    size_mm = 100              # one period: two squares of 50 mm
    contrast = 0.3
    mean_luminance = 0.4

    [[objects]]
    kind = "ground"
    name = "ground"
    texture = "ground"

    [[objects]]
    kind = "cylinder"
    name = "post"
    base_mm = [0, 0, 0]
    radius_mm = 10
    height_mm = 150
    caps = "top"
    solid = "inside"
    texture = { kind = "square", period_mm = 20, angle_deg = 90, contrast = 0.5, mean_luminance = 0.15 }

Sections: ``[world]`` (name, description, ``background``: :class:`UniformBackground`, :class:`SkyBackground` or
:class:`PanoramaBackground`; ``free_space``: :class:`FreeSpace`, the region poses are drawn from),
``[textures.NAME]`` (named textures, each a table with a ``kind``: :data:`TEXTURE_KINDS`) and ``[[objects]]``
(each with a ``kind``: :data:`OBJECT_KINDS`, a ``texture`` (a name of ``[textures]`` or an inline table;
default uniform 0.5), an optional ``motion`` (:class:`Motion`) and ``solid`` (which side of it is solid, for
the pose checks)). Every field is documented on its model (``description=``). Unknown keys, bad values,
unknown texture names, missing or broken files are :class:`WorldError` s, one line naming the field by its
dotted path (``objects.2.box.size_mm: Input should be greater than 0``). File paths (meshes, images) are
relative to the world file's folder. The Python API also takes arrays where a file would go (an image
texture's ``array``, a mesh's ``vertices_mm`` / ``faces`` / ``uv_mm``).

:func:`load_world` (a file), :func:`loads_world` (TOML text), :func:`world_from_data` (a dict, arrays
allowed) and :func:`world_from_scene` (a guf.vision.scene.Scene) make a :class:`World`; :meth:`World.compile`
gives the renderer's :class:`guf.vision.world.layout.WorldArrays`.

Poses (:meth:`World.check_pose`, :meth:`World.random_poses`): a position is free when it lies in a box of the
free space, inside no solid, and farther than ``clearance_mm`` from every surface. Solids: boxes, spheres,
cylinders with both caps, closed (watertight) meshes and the half-space under a ground are solid inside by
default (``solid = "auto"``); ``solid = "outside"`` makes a box or cylinder a room (the wind tunnel, the arena);
a plane with ``solid = "inside"`` is a wall with nothing behind it; a mesh with ``solid = "below"`` is a terrain
(the space under it is solid). Distances to surfaces are analytic for the primitives and brute force over
triangles for meshes (numpy, with a bounding-box pre-filter: fine up to ~1e5 triangles). Containment in a mesh
is by the parity of the crossings of a vertical ray (numpy; no rtree or embree needed). Moving objects are
checked where they are at time 0.
"""

from __future__ import annotations

import math
import types
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Union, get_args, get_origin

import numpy as np
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, field_validator, model_validator

from guf.errors import GufError
from guf.fields import Finite, Vec3, as_float, is_float, validate_as, where
from guf.vision import scene as _scene
from guf.vision.scene import PoseError
from guf.vision.world import layout as L

__all__ = ["WorldError", "MeshError", "PoseError", "World", "WorldSpec", "load_world", "loads_world",
           "world_from_data", "world_from_scene", "scene_world_data", "is_world_data", "load_mesh_file"]


class WorldError(GufError):
    """A world that does not validate or cannot be built: one line naming the file, the field and the problem."""


class MeshError(WorldError):
    """A mesh that cannot be used: a missing or unreadable file, no faces, non-finite vertices, only degenerate
    triangles."""


# ---------------------------------------------------------------------- field types
Vec2 = tuple[Finite, Finite]
Luminance = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Contrast = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]


def _is_union(ann) -> bool:
    return get_origin(ann) in (Union, types.UnionType)


def _has_float(ann) -> bool:
    """True if the annotation is a float or a union holding one."""
    return is_float(ann) or (_is_union(ann) and any(is_float(a) for a in get_args(ann)))


def _tuple_items(ann):
    """The item type of a tuple annotation (or of the tuple in a union); None if there is no tuple."""
    if get_origin(ann) is tuple:
        args = get_args(ann)
        return args[0] if args else Any
    if _is_union(ann):
        for a in get_args(ann):
            it = _tuple_items(a)
            if it is not None:
                return it
    return None


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, validate_default=True,
                              arbitrary_types_allowed=True)

    @field_validator("*", mode="before")
    @classmethod
    def _ints_as_floats(cls, v, info):
        # TOML writes 5 for 5.0: integers are accepted where a float is declared, TOML arrays where a tuple is
        ann = cls.model_fields[info.field_name].annotation
        if isinstance(v, bool):
            return v
        if isinstance(v, int) and _has_float(ann):
            return as_float(v)
        if isinstance(v, (list, tuple)):
            items = _tuple_items(ann)
            if items is not None:
                return tuple(as_float(x) if is_float(items) else x for x in v)
        return v


def _unit(v, what="vector"):
    n = math.sqrt(sum(x * x for x in v))
    if not n > 1e-12:
        raise ValueError(f"{what} must not be the zero vector")
    return tuple(x / n for x in v)


def _as_array(v, name: str, ndim: int, cols: int | None = None, dtype=float) -> np.ndarray:
    a = np.asarray(v, dtype=dtype)
    if a.ndim != ndim or (cols is not None and a.shape[-1] != cols) or a.size == 0:
        want = f"({'N, ' if ndim == 2 else ''}{cols})" if cols else f"{ndim}-D"
        raise ValueError(f"{name} must be a non-empty array of shape {want}, got shape {a.shape}")
    if dtype is float and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds a non-finite number")
    return a


# ---------------------------------------------------------------------- textures
def _image_array(v):
    """An image given as an array (the Python API): a finite 2-D float array, or None."""
    return None if v is None else _as_array(v, "array", 2)


def _one_source(model, what: str):
    """``model`` (an image texture or a panorama) when exactly one of its file and array is given, else a
    ValueError naming ``what``."""
    if (model.file is None) == (model.array is None):
        raise ValueError(f"{what} needs a file or an array (one of them)")
    return model


class Grating(_Section):
    """A sinusoidal grating of a ``sines`` texture: amplitude contrast * mean_luminance (guf.vision.scene.Grating)."""

    wavelength_mm: Finite = Field(..., gt=0.0, description="spatial wavelength on the surface (mm)")
    angle_deg: Finite = Field(0.0, description="direction of the wave vector from the surface's u axis (deg; 0: "
                              "varies along u)")
    contrast: Contrast = Field(1.0, description="Michelson contrast relative to the texture's mean")
    phase_deg: Finite = Field(0.0, description="phase at u = v = 0 (deg)")


class NoiseSines(_Section):
    """Seeded band-limited noise as sinusoids (guf.vision.scene.Noise): wavelengths log-uniform in the band,
    uniform orientations and phases, RMS contrast exact."""

    seed: int = Field(..., ge=0, description="the random draw's seed")
    contrast_rms: Contrast = Field(0.3, description="RMS of (L - mean) / mean")
    wavelength_min_mm: Finite = Field(5.0, gt=0.0, description="shortest wavelength (mm)")
    wavelength_max_mm: Finite = Field(50.0, gt=0.0, description="longest wavelength (mm)")
    n_components: int = Field(64, ge=1, le=_scene.MAX_NOISE_COMPONENTS, description="sinusoids")

    @model_validator(mode="after")
    def _band(self):
        if self.wavelength_min_mm > self.wavelength_max_mm:
            raise ValueError("wavelength_min_mm must not exceed wavelength_max_mm")
        return self

    def scene_noise(self) -> _scene.Noise:
        """The guf.vision.scene.Noise of these parameters."""
        return _scene.Noise(self.seed, self.contrast_rms, self.wavelength_min_mm, self.wavelength_max_mm,
                            self.n_components)


class UniformTexture(_Section):
    """A constant luminance (M_UNIFORM)."""

    kind: Literal["uniform"]
    mean_luminance: Luminance = Field(0.5, description="the luminance (relative)")


class SinesTexture(_Section):
    """A mean plus sinusoidal gratings and/or band-limited noise, today's scene textures (guf.vision.scene.Texture;
    M_SINES, pre-filtered analytically)."""

    kind: Literal["sines"]
    mean_luminance: Luminance = Field(0.5, description="the mean luminance (relative)")
    gratings: tuple[Grating, ...] = Field((), description="the gratings (wavelength_mm, angle_deg, contrast, "
                                          "phase_deg)")
    noise: NoiseSines | None = Field(None, description="optional noise added to the gratings")
    square_harmonics: int = Field(1, ge=1, le=64, description="1: sinusoids; m > 1: each grating as the first m "
                                  "odd harmonics of a square wave")

    def scene_texture(self) -> _scene.Texture:
        """The guf.vision.scene.Texture of these parameters (its ``components()`` are this material's rows)."""
        gr = tuple(_scene.Grating(g.wavelength_mm, g.angle_deg, g.contrast, g.phase_deg) for g in self.gratings)
        noise = self.noise.scene_noise() if self.noise is not None else None
        return _scene.Texture(self.mean_luminance, gr, noise, self.square_harmonics)


class NoiseSinesTexture(NoiseSines):
    """Seeded band-limited noise as a sum of sinusoids (guf.vision.scene.Noise; M_SINES): :class:`NoiseSines`'s
    parameters about a mean luminance."""

    kind: Literal["noise-sines"]
    mean_luminance: Luminance = Field(0.5, description="the mean luminance (relative)")

    def scene_texture(self) -> _scene.Texture:
        """The guf.vision.scene.Texture of these parameters."""
        return _scene.Texture(self.mean_luminance, (), self.scene_noise())


class CheckerTexture(_Section):
    """A checkerboard (M_CHECKER): L = mean (1 +- contrast); one period (two squares) of ``size_mm`` along u and
    v, or ``size_u_mm`` and ``size_v_mm``."""

    kind: Literal["checker"]
    size_mm: Finite | None = Field(None, gt=0.0, description="one period along u and v: two squares (mm)")
    size_u_mm: Finite | None = Field(None, gt=0.0, description="one period along u (mm; with size_v_mm)")
    size_v_mm: Finite | None = Field(None, gt=0.0, description="one period along v (mm; with size_u_mm)")
    contrast: Contrast = Field(1.0, description="Michelson contrast")
    mean_luminance: Luminance = Field(0.5, description="the mean luminance (relative)")
    phase_u_deg: Finite = Field(0.0, description="phase along u (deg; 360 = one period)")
    phase_v_deg: Finite = Field(0.0, description="phase along v (deg; 360 = one period)")

    @model_validator(mode="after")
    def _sizes(self):
        both = self.size_u_mm is not None and self.size_v_mm is not None
        if self.size_mm is not None and (self.size_u_mm is not None or self.size_v_mm is not None):
            raise ValueError("give size_mm or size_u_mm and size_v_mm, not both")
        if self.size_mm is None and not both:
            raise ValueError("a checker needs size_mm, or size_u_mm and size_v_mm")
        return self

    def sizes_mm(self) -> tuple[float, float]:
        """(period along u, period along v), mm."""
        return (self.size_mm, self.size_mm) if self.size_mm is not None else (self.size_u_mm, self.size_v_mm)


class SquareTexture(_Section):
    """A square-wave grating (M_SQUARE): L = mean (1 +- contrast) along the direction ``angle_deg`` from u."""

    kind: Literal["square"]
    period_mm: Finite = Field(..., gt=0.0, description="one period: a bright and a dark stripe (mm)")
    angle_deg: Finite = Field(0.0, description="direction the luminance varies along, from the u axis (deg; 0: "
                              "stripes across u)")
    contrast: Contrast = Field(1.0, description="Michelson contrast")
    mean_luminance: Luminance = Field(0.5, description="the mean luminance (relative)")
    phase_deg: Finite = Field(0.0, description="phase (deg; 360 = one period; 0: a bright stripe starts at "
                              "u = v = 0)")


class ImageTexture(_Section):
    """An image (M_IMAGE), tiled: one image per size_u_mm x size_v_mm, image x along u, y along v, pre-filtered
    to each ray's footprint by its Gaussian pyramid. ``file`` (PNG, relative to the world file; read as
    luminance in [0, 1]) or, from Python, ``array`` (H, W)."""

    kind: Literal["image"]
    file: str | None = Field(None, description="the image file (PNG), relative to the world file")
    array: Any = Field(None, description="Python API: the image as an (H, W) array instead of a file")
    size_u_mm: Finite = Field(..., gt=0.0, description="one image along u (mm)")
    size_v_mm: Finite = Field(..., gt=0.0, description="one image along v (mm)")
    gain: Finite = Field(1.0, description="L = offset + gain * image")
    offset: Finite = Field(0.0, description="L = offset + gain * image")
    phase_u_deg: Finite = Field(0.0, description="shift along u (deg; 360 = one image)")
    phase_v_deg: Finite = Field(0.0, description="shift along v (deg; 360 = one image)")

    _array = field_validator("array", mode="before")(classmethod(lambda cls, v: _image_array(v)))

    @model_validator(mode="after")
    def _source(self):
        return _one_source(self, "an image texture")


class NoiseTexture(_Section):
    """Seeded 1/f noise as an image (guf.vision.world.textures.noise_image; M_IMAGE): periodic, its power
    spectrum ~ 1/f^(2 exponent) (exponent 1: natural images' statistics), tiled every ``period_mm``."""

    kind: Literal["noise"]
    seed: int = Field(..., ge=0, description="the random draw's seed")
    exponent: Finite = Field(1.0, ge=0.0, le=4.0, description="amplitude spectrum ~ 1/f^exponent (1: natural "
                             "images)")
    contrast_rms: Contrast = Field(0.3, description="RMS of the image about its mean")
    mean_luminance: Luminance = Field(0.5, description="the image's mean")
    period_mm: Finite = Field(500.0, gt=0.0, description="one image (the tile) along u and v (mm)")
    size_px: int = Field(512, ge=16, le=4096, description="image size (pixels per side)")
    min_period_px: Finite = Field(2.0, ge=2.0, description="the finest period in the image (pixels)")


def _kind_tag(v):
    if isinstance(v, str):
        return "name"
    if isinstance(v, dict):
        return v.get("kind")
    return getattr(v, "kind", None)


TEXTURE_CLASSES = {"uniform": UniformTexture, "sines": SinesTexture, "noise-sines": NoiseSinesTexture,
                   "checker": CheckerTexture, "square": SquareTexture, "image": ImageTexture, "noise": NoiseTexture}
#: the texture kinds
TEXTURE_KINDS = tuple(TEXTURE_CLASSES)
_KIND_CHOICES = ", ".join(repr(k) for k in TEXTURE_KINDS)

TextureSpec = Annotated[Union[tuple(Annotated[c, Tag(k)] for k, c in TEXTURE_CLASSES.items())],
                        Discriminator(_kind_tag, custom_error_type="texture_kind",
                                      custom_error_message=f"a texture needs kind = one of {_KIND_CHOICES}")]
TextureRef = Annotated[Union[(Annotated[str, Tag("name")],) + tuple(Annotated[c, Tag(k)]
                                                                   for k, c in TEXTURE_CLASSES.items())],
                       Discriminator(_kind_tag, custom_error_type="texture_kind",
                                     custom_error_message=f"a texture is the name of one of [textures] or a "
                                     f"table with kind = one of {_KIND_CHOICES}")]


# ---------------------------------------------------------------------- background, free space, motion
class UniformBackground(_Section):
    """A ray that meets nothing sees one luminance (BG_UNIFORM)."""

    kind: Literal["uniform"]
    luminance: Luminance = Field(0.5, description="the luminance (relative)")


class SkyBackground(_Section):
    """A sky gradient by elevation (BG_SKY): above the horizon horizon + (zenith - horizon) sin(el)^exponent,
    below it ``below_luminance``."""

    kind: Literal["sky"]
    horizon_luminance: Luminance = Field(0.6, description="at the horizon")
    zenith_luminance: Luminance = Field(1.0, description="straight up")
    below_luminance: Luminance = Field(0.3, description="below the horizon (seen where no ground reaches)")
    exponent: Finite = Field(1.0, gt=0.0, le=100.0, description="shape of the gradient")


class PanoramaBackground(_Section):
    """An equirectangular image as the background (BG_PANORAMA): image x the azimuth from +x towards +y over
    [-180, 180) deg, y the elevation from +90 (row 0) to -90 deg; L = offset + gain * image."""

    kind: Literal["panorama"]
    file: str | None = Field(None, description="the image file (PNG), relative to the world file")
    array: Any = Field(None, description="Python API: the image as an (H, W) array instead of a file")
    yaw_deg: Finite = Field(0.0, description="azimuth offset of the image (deg)")
    gain: Finite = Field(1.0, description="L = offset + gain * image")
    offset: Finite = Field(0.0, description="L = offset + gain * image")

    _array = field_validator("array", mode="before")(classmethod(lambda cls, v: _image_array(v)))

    @model_validator(mode="after")
    def _source(self):
        return _one_source(self, "a panorama")


BACKGROUND_CLASSES = {"uniform": UniformBackground, "sky": SkyBackground, "panorama": PanoramaBackground}
BackgroundSpec = Annotated[Union[tuple(Annotated[c, Tag(k)] for k, c in BACKGROUND_CLASSES.items())],
                           Discriminator(_kind_tag, custom_error_type="background_kind",
                                         custom_error_message="a background needs kind = one of 'uniform', 'sky', "
                                         "'panorama'")]


class FreeBox(_Section):
    """An axis-aligned box of the free space (world mm)."""

    min_mm: Vec3 = Field(..., description="the low corner (x, y, z), mm")
    max_mm: Vec3 = Field(..., description="the high corner (x, y, z), mm")

    @model_validator(mode="after")
    def _order(self):
        if any(b <= a for a, b in zip(self.min_mm, self.max_mm)):
            raise ValueError(f"max_mm must exceed min_mm on every axis, got min_mm = {list(self.min_mm)}, "
                             f"max_mm = {list(self.max_mm)}")
        return self


class FreeSpace(_Section):
    """The region poses are drawn from and checked against: a box (``min_mm``, ``max_mm``) or a union of
    ``boxes``; a pose is free there when it is inside no solid and farther than ``clearance_mm`` from every
    surface."""

    min_mm: Vec3 | None = Field(None, description="one box's low corner (x, y, z), mm")
    max_mm: Vec3 | None = Field(None, description="one box's high corner (x, y, z), mm")
    boxes: tuple[FreeBox, ...] = Field((), description="several boxes (their union), instead of min_mm/max_mm")
    clearance_mm: Finite = Field(10.0, ge=0.0, description="the least distance of a free pose to any surface (mm)")

    @model_validator(mode="after")
    def _boxes(self):
        one = self.min_mm is not None or self.max_mm is not None
        if one and self.boxes:
            raise ValueError("give min_mm and max_mm or boxes, not both")
        if one:
            if self.min_mm is None or self.max_mm is None:
                raise ValueError("a free-space box needs min_mm and max_mm")
            if any(b <= a for a, b in zip(self.min_mm, self.max_mm)):
                raise ValueError(f"max_mm must exceed min_mm on every axis, got min_mm = {list(self.min_mm)}, "
                                 f"max_mm = {list(self.max_mm)}")
        elif not self.boxes:
            raise ValueError("the free space needs min_mm and max_mm (or boxes)")
        return self

    def box_list(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The boxes as (lo (3,), hi (3,)) arrays, mm."""
        if self.boxes:
            return [(np.array(b.min_mm), np.array(b.max_mm)) for b in self.boxes]
        return [(np.array(self.min_mm), np.array(self.max_mm))]

    def describe(self) -> str:
        """The boxes as text: '[x0, x1] x [y0, y1] x [z0, z1] mm' joined by ' + '."""
        return " + ".join(" x ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo, hi)) + " mm" for lo, hi in self.box_list())


class Motion(_Section):
    """An object's motion: constant velocities from time 0 (the layout's obj_motion)."""

    velocity_mm_s: Vec3 = Field((0.0, 0.0, 0.0), description="the object's velocity (world, mm/s)")
    texture_velocity_mm_s: Vec2 = Field((0.0, 0.0), description="the texture's velocity on the surface (du/dt, "
                                        "dv/dt, mm/s)")
    spin_deg_s: Finite = Field(0.0, description="cylinders and spheres: turning about the axis (deg/s; the "
                               "texture moves du/dt = radius * omega, towards increasing azimuth); a disc's "
                               "texture cannot turn (the layout moves textures along u and v only), so a "
                               "spinning disc or cap must be uniform, which looks the same turning or not")


# ---------------------------------------------------------------------- objects
Solid = Literal["auto", "inside", "outside", "none", "below"]
_SOLID_DESC = ("which side is solid for the pose checks: auto (boxes, spheres, cylinders with both caps, "
               "closed meshes and the ground: inside; the rest: none), inside, outside (a room: the box or "
               "cylinder around the free space), none (only the clearance), below (meshes: a terrain, the space "
               "under it)")


class _Object(_Section):
    name: str | None = Field(None, description="the object's name in messages (default objects.<index>)")
    texture: TextureRef | None = Field(None, description="a name of [textures] or an inline texture table "
                                       "(default: uniform 0.5)")
    motion: Motion | None = Field(None, description="constant motion from time 0")
    solid: Solid = Field("auto", description=_SOLID_DESC)

    #: the values of ``solid`` this kind takes
    solid_choices: ClassVar[tuple[str, ...]] = ("auto", "inside", "outside", "none")

    @field_validator("normal", "axis", "u_axis", "v_axis", check_fields=False)
    @classmethod
    def _unit_vectors(cls, v, info):
        return None if v is None else _unit(v, info.field_name)

    @model_validator(mode="after")
    def _solid_ok(self):
        if self.solid not in type(self).solid_choices:
            raise ValueError(f"solid = {self.solid!r} is not for a {self.kind} (choose one of "
                             f"{', '.join(type(self).solid_choices)})")
        if self.motion is not None and self.motion.spin_deg_s != 0.0 and self.kind not in ("cylinder", "sphere",
                                                                                          "disc"):
            raise ValueError(f"motion.spin_deg_s is for cylinders, spheres and discs, not a {self.kind}")
        return self


class PlaneObject(_Object):
    """An infinite plane through ``point_mm`` with unit ``normal`` (K_PLANE); u along ``u_axis`` (default: world
    x in the plane, or y), v along ``v_axis`` (default normal x u_axis; give it for a left-handed frame)."""

    kind: Literal["plane"]
    point_mm: Vec3 = Field((0.0, 0.0, 0.0), description="a point of the plane, its (u, v) origin (mm)")
    normal: Vec3 = Field((0.0, 0.0, 1.0), description="unit normal (inside = behind it, against the normal)")
    u_axis: Vec3 | None = Field(None, description="the u direction (unit, in the plane)")
    v_axis: Vec3 | None = Field(None, description="the v direction (unit, in the plane, perpendicular to u)")
    solid_choices: ClassVar[tuple[str, ...]] = ("auto", "inside", "outside", "none")


class GroundObject(_Object):
    """Open ground to the horizon: the infinite plane z = height_mm (K_PLANE), u = x, v = y; the half-space
    below it is solid (solid = auto)."""

    kind: Literal["ground"]
    height_mm: Finite = Field(0.0, description="the ground's height (world z, mm)")
    solid_choices: ClassVar[tuple[str, ...]] = ("auto", "inside", "none")


class RectObject(_Object):
    """A finite rectangle (K_RECT) centred at ``centre_mm``, ``size_mm`` = (along u, along v)."""

    kind: Literal["rect"]
    centre_mm: Vec3 = Field(..., description="the centre, the (u, v) origin (mm)")
    size_mm: tuple[Annotated[float, Field(gt=0.0, allow_inf_nan=False)], Annotated[float, Field(
        gt=0.0, allow_inf_nan=False)]] = Field(..., description="full sizes along u and v (mm)")
    normal: Vec3 = Field((0.0, 0.0, 1.0), description="unit normal")
    u_axis: Vec3 | None = Field(None, description="the u direction (unit, in the plane; default world x or y)")
    v_axis: Vec3 | None = Field(None, description="the v direction (default normal x u_axis)")
    solid_choices: ClassVar[tuple[str, ...]] = ("auto", "none")


PositiveVec3 = tuple[Annotated[float, Field(gt=0.0, allow_inf_nan=False)],
                     Annotated[float, Field(gt=0.0, allow_inf_nan=False)],
                     Annotated[float, Field(gt=0.0, allow_inf_nan=False)]]


class BoxFaces(_Section):
    """Per-face textures of a box (each a texture name or table; a face not given takes the box's texture).
    Faces in the box's frame: front +x, back -x, left +y, right -y, top +z, bottom -z."""

    front: TextureRef | None = Field(None, description="+x face (u, v along the box's y, z)")
    back: TextureRef | None = Field(None, description="-x face (u, v along the box's y, z)")
    left: TextureRef | None = Field(None, description="+y face (u, v along the box's x, z)")
    right: TextureRef | None = Field(None, description="-y face (u, v along the box's x, z)")
    top: TextureRef | None = Field(None, description="+z face (u, v along the box's x, y)")
    bottom: TextureRef | None = Field(None, description="-z face (u, v along the box's x, y)")


BOX_FACES = ("front", "back", "left", "right", "top", "bottom")


class BoxObject(_Object):
    """A box: its six faces, each a K_RECT with (u, v) from the face's centre (BoxFaces). Solid inside by default;
    ``solid = "outside"`` makes it a room."""

    kind: Literal["box"]
    centre_mm: Vec3 = Field(..., description="the centre (mm)")
    size_mm: PositiveVec3 = Field(..., description="full sizes along the box's x, y, z (mm)")
    rotate_deg: Vec3 = Field((0.0, 0.0, 0.0), description="rotation (a, b, c) about world x, then y, then z "
                             "(deg): R = Rz(c) Ry(b) Rx(a)")
    faces: BoxFaces | None = Field(None, description="per-face textures")


class DiscObject(_Object):
    """A disc (K_DISC) centred at ``centre_mm`` with unit ``normal``; (u, v) from the centre."""

    kind: Literal["disc"]
    centre_mm: Vec3 = Field(..., description="the centre (mm)")
    radius_mm: Finite = Field(..., gt=0.0, description="radius (mm)")
    normal: Vec3 = Field((0.0, 0.0, 1.0), description="unit normal")
    u_axis: Vec3 | None = Field(None, description="the u direction (unit, in the plane; default world x or y)")
    v_axis: Vec3 | None = Field(None, description="the v direction (default normal x u_axis)")
    solid_choices: ClassVar[tuple[str, ...]] = ("auto", "none")


class CylinderObject(_Object):
    """A cylinder (K_CYLINDER) from ``base_mm`` along the unit ``axis`` (any direction: vertical posts and drums,
    horizontal rods) for ``height_mm`` (inf: unbounded), u = radius * azimuth (from ``u_axis`` towards
    axis x u_axis), v = height along the axis; ``caps`` add K_DISC ends."""

    kind: Literal["cylinder"]
    base_mm: Vec3 = Field(..., description="the centre of the base (mm)")
    axis: Vec3 = Field((0.0, 0.0, 1.0), description="unit axis, base to top")
    u_axis: Vec3 | None = Field(None, description="azimuth 0 (unit, perpendicular to the axis; default world x "
                                "or y made perpendicular)")
    radius_mm: Finite = Field(..., gt=0.0, description="radius (mm)")
    height_mm: float = Field(..., gt=0.0, description="length along the axis (mm; inf: unbounded)")
    caps: bool | Literal["top", "bottom"] = Field(False, description="end discs: true (both), 'top', 'bottom' or "
                                                  "false")
    cap_texture: TextureRef | None = Field(None, description="the caps' texture (default the cylinder's)")

    @field_validator("height_mm")
    @classmethod
    def _height(cls, v):
        if math.isnan(v):
            raise ValueError("height_mm must be a number (inf for an unbounded cylinder)")
        return v

    @model_validator(mode="after")
    def _caps(self):
        if self.caps is not False and not math.isfinite(self.height_mm):
            raise ValueError("caps need a finite height_mm")
        if self.solid == "inside" and not math.isfinite(self.height_mm):
            raise ValueError("solid = 'inside' needs a finite height_mm")
        return self

    def cap_ends(self) -> tuple[str, ...]:
        """The capped ends: () , ('bottom',), ('top',) or ('bottom', 'top')."""
        return {True: ("bottom", "top"), False: (), "top": ("top",), "bottom": ("bottom",)}[self.caps]


class SphereObject(_Object):
    """A sphere (K_SPHERE): u = radius * azimuth about ``axis`` from ``u_axis``, v = radius * elevation."""

    kind: Literal["sphere"]
    centre_mm: Vec3 = Field(..., description="the centre (mm)")
    radius_mm: Finite = Field(..., gt=0.0, description="radius (mm)")
    axis: Vec3 = Field((0.0, 0.0, 1.0), description="unit pole axis")
    u_axis: Vec3 | None = Field(None, description="azimuth 0 (unit, perpendicular to the axis)")


class MeshObject(_Object):
    """A triangle mesh (K_MESH) from a file (OBJ, PLY, STL, read by trimesh; a scene's parts joined into one
    mesh) or, from Python, arrays; transformed v -> R (scale v) + translate, R = Rz(c) Ry(b) Rx(a).
    Texture coordinates (mm): the file's (or ``uv_mm``'s) times ``uv_unit_mm``, or a planar projection along
    ``project_axis`` (z: (u, v) = (x, y); y: (x, z); x: (y, z), world mm after the transform)."""

    kind: Literal["mesh"]
    file: str | None = Field(None, description="the mesh file (OBJ, PLY, STL), relative to the world file")
    vertices_mm: Any = Field(None, description="Python API or inline: vertices (V, 3) in the mesh's units")
    faces: Any = Field(None, description="Python API or inline: triangles (F, 3) of vertex indices (from 0)")
    uv_mm: Any = Field(None, description="Python API or inline: per-vertex texture coordinates (V, 2)")
    scale: float | Vec3 = Field(1.0, description="scale factor (or per axis) from the file's units to mm")
    rotate_deg: Vec3 = Field((0.0, 0.0, 0.0), description="rotation (a, b, c) about world x, y, z (deg)")
    translate_mm: Vec3 = Field((0.0, 0.0, 0.0), description="translation after the rotation (mm)")
    uv: Literal["auto", "file", "project"] = Field("auto", description="texture coordinates: auto (the file's "
                                                   "if it has them, else projected), file, project")
    project_axis: Literal["x", "y", "z"] = Field("z", description="the projection's axis (uv = project)")
    uv_unit_mm: Vec2 | None = Field(None, description="mm per unit of the file's texture coordinates (default: "
                                    "one image of an image or noise texture per unit, else 1 mm)")
    solid_choices: ClassVar[tuple[str, ...]] = ("auto", "inside", "outside", "none", "below")

    @field_validator("vertices_mm", mode="before")
    @classmethod
    def _vertices(cls, v):
        return None if v is None else _as_array(v, "vertices_mm", 2, 3)

    @field_validator("faces", mode="before")
    @classmethod
    def _faces(cls, v):
        if v is None:
            return None
        a = np.asarray(v)
        if not (np.issubdtype(a.dtype, np.integer) or a.size == 0):
            raise ValueError("faces must be integer vertex indices")
        return _as_array(a, "faces", 2, 3, dtype=np.int64)

    @field_validator("uv_mm", mode="before")
    @classmethod
    def _uv(cls, v):
        return None if v is None else _as_array(v, "uv_mm", 2, 2)

    @field_validator("scale")
    @classmethod
    def _scale(cls, v):
        vals = v if isinstance(v, tuple) else (v,)
        if not all(math.isfinite(x) and x != 0.0 for x in vals):
            raise ValueError("scale must be finite and non-zero")
        return v

    @model_validator(mode="after")
    def _source(self):
        arrays = self.vertices_mm is not None or self.faces is not None
        if (self.file is None) == (not arrays):
            raise ValueError("a mesh needs a file or vertices_mm and faces (one of them)")
        if arrays and (self.vertices_mm is None or self.faces is None):
            raise ValueError("a mesh from arrays needs vertices_mm and faces")
        if self.uv_mm is not None and self.vertices_mm is not None and len(self.uv_mm) != len(self.vertices_mm):
            raise ValueError(f"uv_mm has {len(self.uv_mm)} rows for {len(self.vertices_mm)} vertices")
        if self.file is not None and self.uv_mm is not None:
            raise ValueError("uv_mm is for a mesh from arrays")
        return self


OBJECT_CLASSES = {"plane": PlaneObject, "ground": GroundObject, "rect": RectObject, "box": BoxObject,
                  "disc": DiscObject, "cylinder": CylinderObject, "sphere": SphereObject, "mesh": MeshObject}
#: the object kinds
OBJECT_KINDS = tuple(OBJECT_CLASSES)
ObjectSpec = Annotated[Union[tuple(Annotated[c, Tag(k)] for k, c in OBJECT_CLASSES.items())],
                       Discriminator(_kind_tag, custom_error_type="object_kind",
                                     custom_error_message="an object needs kind = one of "
                                     + ", ".join(repr(k) for k in OBJECT_CLASSES))]


class WorldInfo(_Section):
    """The ``[world]`` table: name, description, background and free space."""

    name: str = Field(..., min_length=1, description="the world's name")
    description: str = Field("", description="what the world is, and where its dimensions come from")
    background: BackgroundSpec = Field(UniformBackground(kind="uniform"), description="what a ray that meets "
                                       "nothing sees: uniform, sky or panorama")
    free_space: FreeSpace = Field(..., description="the region poses are drawn from, and the clearance")


class WorldSpec(_Section):
    """A world file's data, validated: ``world`` (:class:`WorldInfo`), named ``textures`` and ``objects``."""

    world: WorldInfo
    textures: dict[str, TextureSpec] = Field(default_factory=dict, description="named textures")
    objects: tuple[ObjectSpec, ...] = Field((), description="the objects")

    @model_validator(mode="after")
    def _references(self):
        for name in self.textures:
            if not name.strip():
                raise ValueError("textures: a texture name must not be empty")
        seen = {}
        for i, ob in enumerate(self.objects):
            nm = object_name(ob, i)
            if nm in seen:
                raise ValueError(f"objects.{i}: name {nm!r} is already that of objects.{seen[nm]}")
            seen[nm] = i
            for where, ref in texture_refs(ob):
                if isinstance(ref, str) and ref not in self.textures:
                    known = ", ".join(sorted(self.textures)) or "none defined"
                    raise ValueError(f"objects.{i}.{where}: unknown texture {ref!r} (textures: {known})")
            spin = ob.motion.spin_deg_s if ob.motion is not None else 0.0
            if spin != 0.0:
                discs = ([("texture", ob.texture)] if ob.kind == "disc" else
                         [("cap_texture" if ob.cap_texture is not None else "texture",
                           ob.cap_texture if ob.cap_texture is not None else ob.texture)]
                         if ob.kind == "cylinder" and ob.caps is not False else [])
                for where, ref in discs:
                    tex = self.textures.get(ref) if isinstance(ref, str) else ref
                    if tex is not None and tex.kind != "uniform":
                        raise ValueError(f"objects.{i}.{where}: a spinning disc or cap needs a uniform texture "
                                         "(the layout cannot turn a texture on a disc)")
        return self


def object_name(ob, index: int) -> str:
    """An object's name: its ``name``, else ``objects.<index>``."""
    return ob.name if ob.name is not None else f"objects.{index}"


def texture_refs(ob) -> list[tuple[str, Any]]:
    """(field path, texture reference) of every texture an object spec names or holds."""
    out = [("texture", ob.texture)]
    if ob.kind == "box" and ob.faces is not None:
        out += [(f"faces.{f}", getattr(ob.faces, f)) for f in BOX_FACES if getattr(ob.faces, f) is not None]
    if ob.kind == "cylinder" and ob.cap_texture is not None:
        out.append(("cap_texture", ob.cap_texture))
    return out


# ---------------------------------------------------------------------- loading
def _format_errors(e: ValidationError) -> str:
    lines = []
    for err in e.errors():
        msg = err["msg"]
        inp = err.get("input")
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        msg = msg.removeprefix("Value error, ")
        if err["type"] in ("texture_kind", "background_kind", "object_kind") and isinstance(inp, dict):
            lines.append(f"{where(err['loc'])}: {msg}" + (f" (got kind = {inp['kind']!r})" if "kind" in inp
                                                          else " (no kind given)"))
            continue
        got = repr(inp) if not isinstance(inp, np.ndarray) else f"an array of shape {inp.shape}"
        got = got if len(got) <= 80 else got[:60] + f"... ({len(got)} characters)"
        show = err["type"] != "extra_forbidden" and not isinstance(inp, dict) and not isinstance(inp, BaseModel)
        at = f"{where(err['loc'])}: " if err["loc"] else ""  # the top level's checks name their fields
        lines.append(f"{at}{msg}" + (f" (got {got})" if show else ""))
    return "; ".join(lines)


def is_world_data(data) -> bool:
    """True if TOML data is a world (its top level has a ``[world]`` table), not an experiment config."""
    return isinstance(data, dict) and isinstance(data.get("world"), dict)


def world_from_data(data: dict, source: str = "world", base_dir=".") -> "World":
    """A :class:`World` from plain data (a TOML file's tables; from Python, arrays allowed where the fields say
    so), file paths relative to ``base_dir``. WorldError naming ``source`` and the field when it is not one."""
    spec = validate_as(WorldSpec, data, source, "world", WorldError, _format_errors)
    return World(spec, source=source, base_dir=base_dir)


def loads_world(text: str, source: str = "world", base_dir=".") -> "World":
    """A :class:`World` from TOML text; file paths in it are relative to ``base_dir``."""
    from guf.io import parse_toml

    return world_from_data(parse_toml(text, source, WorldError, "world"), source, base_dir)


def load_world(path) -> "World":
    """Read and validate a world file (TOML): the :class:`World`, its meshes and images loaded and checked.
    WorldError for a missing file, bad TOML, an invalid field or a missing or broken mesh or image."""
    from guf.io import read_toml_text

    path = Path(path)
    return loads_world(read_toml_text(path, WorldError, "world"), source=str(path), base_dir=path.parent)


# ---------------------------------------------------------------------- geometry helpers
def rotation_deg(abc) -> np.ndarray:
    """R = Rz(c) Ry(b) Rx(a) (3, 3) for (a, b, c) deg about world x, y, z (right-handed, active)."""
    from guf.conventions import rot_x, rot_y, rot_z

    a, b, c = (math.radians(x) for x in abc)
    return rot_z(c) @ rot_y(b) @ rot_x(a)


def _perp_axis(n: np.ndarray, u) -> np.ndarray:
    """A unit vector perpendicular to n: ``u`` made perpendicular (a ValueError if it is parallel), or world x
    (world y when n is along x) made perpendicular."""
    if u is None:
        u = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.asarray(u, float)
    u = u - (u @ n) * n
    nu = np.linalg.norm(u)
    if nu < 1e-9:
        raise ValueError("u_axis is parallel to the normal or axis")
    return u / nu


def _frame(normal, u_axis=None, v_axis=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, e_u, e_v) orthonormal: n the unit normal, e_u from u_axis (see _perp_axis), e_v = v_axis (which must
    be perpendicular to both, either sign) or n x e_u."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    eu = _perp_axis(n, u_axis)
    if v_axis is None:
        ev = np.cross(n, eu)
    else:
        ev = np.asarray(v_axis, float)
        ev = ev / np.linalg.norm(ev)
        if abs(ev @ n) > 1e-9 or abs(ev @ eu) > 1e-9:
            raise ValueError("v_axis must be perpendicular to the normal and to u_axis")
    return n, eu, ev


def _geom(o, n, eu, ev, *sizes) -> np.ndarray:
    g = np.zeros(L.GEOM_WIDTH)
    g[0:3], g[3:6], g[6:9], g[9:12] = o, n, eu, ev
    for i, s in enumerate(sizes):
        g[12 + i] = s
    return g


def triangle_distance(P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Distances (K,) from the points P (K, 3) to the triangles (A, B, C) (each (K, 3)), pairwise (Ericson,
    Real-Time Collision Detection 5.1.5, vectorised)."""
    ab, ac, ap = B - A, C - A, P - A
    bp, cp = P - B, P - C

    def dot(x, y):
        return np.einsum("ij,ij->i", x, y)

    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        v, w = vb / den, vc / den
        Q = A + ab * v[:, None] + ac * w[:, None]
        # the regions in reverse order of Ericson's tests, each overriding the ones before
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        Q = np.where(m[:, None], B + (C - B) * t[:, None], Q)
        t = d2 / (d2 - d6)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        Q = np.where(m[:, None], A + ac * t[:, None], Q)
        m = (d6 >= 0) & (d5 <= d6)
        Q = np.where(m[:, None], C, Q)
        t = d1 / (d1 - d3)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        Q = np.where(m[:, None], A + ab * t[:, None], Q)
        m = (d3 >= 0) & (d4 <= d3)
        Q = np.where(m[:, None], B, Q)
        m = (d1 <= 0) & (d2 <= 0)
        Q = np.where(m[:, None], A, Q)
    return np.linalg.norm(P - Q, axis=1)


#: the most point-triangle pairs tested at once (memory of the brute-force mesh queries)
PAIR_CHUNK = 4_000_000


class _MeshGeometry:
    """A mesh's triangles (T, 9) in the world (mm) with their boxes, for distances and containment."""

    def __init__(self, tri_v: np.ndarray):
        self.tri = np.ascontiguousarray(tri_v, float)
        V = self.tri.reshape(-1, 3, 3)
        self.lo, self.hi = V.min(axis=1), V.max(axis=1)

    def _pairs(self, P, lo, hi, fn, init, reduce):
        """fn over the (point, triangle) pairs whose points lie in the triangle's box [lo, hi] (per triangle),
        per point reduced by ``reduce`` into ``init``."""
        out = np.full(P.shape[0], init, dtype=float)
        T = self.tri.shape[0]
        step = max(1, PAIR_CHUNK // max(T, 1))
        for s in range(0, P.shape[0], step):
            p = P[s:s + step]
            m = np.all((p[:, None, :] >= lo[None]) & (p[:, None, :] <= hi[None]), axis=2)
            i, j = np.nonzero(m)
            if i.size:
                val = fn(p[i], j)
                reduce(out[s:s + step], i, val)
        return out

    def distance(self, P: np.ndarray, max_mm: float) -> np.ndarray:
        """(n,) distances of P (n, 3) to the mesh, exact where below ``max_mm`` (else inf or the exact value)."""
        if not math.isfinite(max_mm):
            max_mm = 1e300
        tri = self.tri

        def fn(p, j):
            return triangle_distance(p, tri[j, 0:3], tri[j, 3:6], tri[j, 6:9])

        return self._pairs(P, self.lo - max_mm, self.hi + max_mm, fn, np.inf, np.minimum.at)

    def crossings_up(self, P: np.ndarray) -> np.ndarray:
        """(n,) the number of triangles the vertical ray from each point upward (+z) crosses."""
        tri = self.tri
        lo = self.lo.copy()
        hi = self.hi.copy()
        lo[:, 2] = -np.inf  # the triangle may be anywhere above the point

        def fn(p, j):
            ax, ay, az = tri[j, 0], tri[j, 1], tri[j, 2]
            bx, by, bz = tri[j, 3], tri[j, 4], tri[j, 5]
            cx, cy, cz = tri[j, 6], tri[j, 7], tri[j, 8]
            px, py = p[:, 0], p[:, 1]
            # edge functions of b->c, c->a, a->b at p (in xy); a zero (the ray through an edge or a vertex) takes
            # the sign it has for p moved by (eps, eps^2) (simulation of simplicity), so that a ray through an edge
            # or vertex shared by triangles crosses exactly one of them. Each edge is evaluated from its
            # lexicographically first end, so the two triangles sharing it get the same number (of either sign)
            def side(ox, oy, qx, qy):
                swap = (ox > qx) | ((ox == qx) & (oy > qy))
                ox, oy, qx, qy = (np.where(swap, qx, ox), np.where(swap, qy, oy), np.where(swap, ox, qx),
                                  np.where(swap, oy, qy))
                w = (qx - ox) * (py - oy) - (qy - oy) * (px - ox)
                tie = np.where(qy != oy, -(qy - oy), qx - ox)
                s = np.sign(np.where(w != 0, w, tie))
                return np.where(swap, -w, w), np.where(swap, -s, s)

            w0, s0 = side(bx, by, cx, cy)
            w1, s1 = side(cx, cy, ax, ay)
            w2, s2 = side(ax, ay, bx, by)
            area = w0 + w1 + w2
            inside = (s0 == s1) & (s1 == s2) & (s0 != 0) & ((bx - ax) * (cy - ay) - (by - ay) * (cx - ax) != 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                z = (w0 * az + w1 * bz + w2 * cz) / area
            return (inside & (z > p[:, 2])).astype(float)

        return self._pairs(P, lo, hi, fn, 0.0, np.add.at).astype(np.int64)


# ---------------------------------------------------------------------- meshes
def load_mesh_file(path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(vertices (V, 3), faces (F, 3) int64, uv (V, 2) or None) of a mesh file (OBJ, PLY, STL and what else
    trimesh reads; a scene's parts joined into one mesh), read by trimesh without processing (the file's
    vertex order kept). MeshError naming the file when it is missing or unreadable."""
    import logging

    import trimesh

    path = Path(path)
    if not path.is_file():
        raise MeshError(f"no mesh file {str(path)!r}")
    log = logging.getLogger("trimesh")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        m = trimesh.load(str(path), force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds for a broken file
        msg = " ".join(str(e).split()) or type(e).__name__
        raise MeshError(f"mesh file {str(path)!r} cannot be read: {msg[:200]}") from None
    finally:
        log.setLevel(level)
    if not isinstance(m, trimesh.Trimesh):
        raise MeshError(f"mesh file {str(path)!r} holds no triangle mesh (got {type(m).__name__})")
    V = np.asarray(m.vertices, float)
    F = np.asarray(m.faces, np.int64).reshape(-1, 3) if len(m.faces) else np.zeros((0, 3), np.int64)
    uv = getattr(m.visual, "uv", None) if getattr(m.visual, "kind", None) == "texture" else None
    if uv is not None:
        uv = np.asarray(uv, float)
        if uv.shape != (V.shape[0], 2):
            uv = None
    return V, F, uv


def _mesh_triangles(V: np.ndarray, F: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(tri_v (T, 9), kept (T,) face indices) of the non-degenerate faces; MeshError (naming ``what``) for no
    faces, bad indices, non-finite vertices or degenerate faces only."""
    if F.shape[0] == 0:
        raise MeshError(f"{what} has no faces")
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
        raise MeshError(f"{what} has no vertices")
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise MeshError(f"{what}: a face refers to a vertex that does not exist (indices 0..{V.shape[0] - 1})")
    if not np.all(np.isfinite(V)):
        bad = int(np.argmax(~np.all(np.isfinite(V), axis=1)))
        raise MeshError(f"{what}: vertex {bad} is not finite ({V[bad].tolist()})")
    T = V[F]  # (F, 3, 3)
    area2 = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    scale = max(float(np.ptp(V, axis=0).max()), 1e-300)
    keep = np.nonzero(area2 > 1e-12 * scale * scale)[0]
    if keep.size == 0:
        raise MeshError(f"{what}: every one of its {F.shape[0]} triangles is degenerate (zero area)")
    return T[keep].reshape(-1, 9), keep


def _watertight(tri_v: np.ndarray) -> bool:
    """True if the triangles (T, 9) close a volume: after merging equal vertices (to 1e-9 mm) every edge is
    shared by exactly two triangles (trimesh's is_watertight rule, in numpy: no trimesh import for array meshes)."""
    _, inv = np.unique(np.round(tri_v.reshape(-1, 3), 9) + 0.0, axis=0, return_inverse=True)
    F = inv.reshape(-1, 3)
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(E, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


# ---------------------------------------------------------------------- the world
class _Part:
    """One compiled surface row: kind, geom, the spec object's index, its material key, its motion."""

    __slots__ = ("kind", "geom", "obj", "mat", "motion", "mesh")

    def __init__(self, kind, geom, obj, mat, motion, mesh=None):
        self.kind, self.geom, self.obj, self.mat, self.motion, self.mesh = kind, geom, obj, mat, motion, mesh


class World:
    """A validated world with its meshes and images loaded: :meth:`compile` (the renderer's arrays, cached),
    :attr:`luminance_range`, :meth:`check_pose`, :meth:`random_poses`. Made by :func:`load_world`,
    :func:`loads_world`, :func:`world_from_data` or :func:`world_from_scene`."""

    #: candidate positions tried per batch, and the most tried, when looking for free poses
    BATCH = 512
    MAX_TRIES = 200_000

    def __init__(self, spec: WorldSpec, source: str = "world", base_dir="."):
        self.spec = spec
        self.source = source
        self.base_dir = Path(base_dir)
        self._arrays = None
        self._textures = dict(spec.textures)
        self._images: list[np.ndarray] = []
        self._image_of: dict[int, int] = {}  # id(texture model) -> image id
        self._meshes: dict[int, tuple] = {}  # object index -> (tri_v, tri_uv, closed, _MeshGeometry)
        try:
            self._load_images()
            self._load_meshes()
            self._parts = self._build_parts()
        except (MeshError, WorldError) as e:
            raise type(e)(f"{source}: {e}") from None
        self._check_room()

    # ----------------------------------------------------------- properties
    @property
    def name(self) -> str:
        """The world's name."""
        return self.spec.world.name

    @property
    def description(self) -> str:
        """The world's description."""
        return self.spec.world.description

    @property
    def free_space(self) -> FreeSpace:
        """The free space (boxes and clearance)."""
        return self.spec.world.free_space

    @property
    def n_objects(self) -> int:
        """Objects in the world file (a box or a capped cylinder is one object of several surfaces)."""
        return len(self.spec.objects)

    @property
    def n_triangles(self) -> int:
        """Triangles of all meshes."""
        return int(sum(m[0].shape[0] for m in self._meshes.values()))

    @property
    def n_images(self) -> int:
        """Images (image and noise textures used by objects, the panorama)."""
        return len(self.compile().img_first) - 1

    @property
    def surface_names(self) -> list[str]:
        """The name of the object each compiled surface row (obj_kind's rows) belongs to."""
        return [object_name(self.spec.objects[p.obj], p.obj) for p in self._parts]

    # ----------------------------------------------------------- loading
    def _path(self, file: str) -> Path:
        p = Path(file)
        return p if p.is_absolute() else self.base_dir / p

    def _image(self, tex, where: str) -> np.ndarray:
        from guf.vision.world import textures as T

        if tex.kind == "noise":
            try:
                return np.asarray(T.noise_image(tex.seed, size_px=tex.size_px, exponent=tex.exponent,
                                                contrast_rms=tex.contrast_rms, mean=tex.mean_luminance,
                                                min_period_px=tex.min_period_px), float)
            except ValueError as e:  # GufError is one
                raise WorldError(f"{where}: {' '.join(str(e).split())}") from None
        if tex.array is not None:
            return np.asarray(tex.array, float)
        path = self._path(tex.file)
        if not path.is_file():
            raise WorldError(f"{where}.file: no image file {str(path)!r}")
        try:
            return np.asarray(T.load_image(path), float)
        except GufError as e:
            raise WorldError(f"{where}.file: {e}") from None
        except (OSError, ValueError) as e:
            raise WorldError(f"{where}.file: image {str(path)!r} cannot be read: {e}") from None

    def _load_images(self):
        """Every image texture (named, inline) and the panorama, loaded once each."""
        for name, tex in self.spec.textures.items():
            if tex.kind in ("image", "noise"):
                self._add_image(tex, f"textures.{name}")
        for i, ob in enumerate(self.spec.objects):
            for where, ref in texture_refs(ob):
                if ref is not None and not isinstance(ref, str) and ref.kind in ("image", "noise"):
                    self._add_image(ref, f"objects.{i}.{where}")
        bg = self.spec.world.background
        if bg.kind == "panorama":
            self._add_image(bg, "world.background")

    def _add_image(self, tex, where):
        if id(tex) in self._image_of:
            return
        img = self._image(tex, where)
        if img.ndim != 2 or img.size == 0 or not np.all(np.isfinite(img)):
            raise WorldError(f"{where}: the image must be a finite (H, W) array, got shape {img.shape}")
        self._image_of[id(tex)] = len(self._images)
        self._images.append(img)

    def _resolve(self, ref):
        """The texture model a reference names (None: the default uniform 0.5)."""
        if ref is None:
            return _DEFAULT_TEXTURE
        return self._textures[ref] if isinstance(ref, str) else ref

    def _load_meshes(self):
        for i, ob in enumerate(self.spec.objects):
            if ob.kind != "mesh":
                continue
            where = f"objects.{i} (mesh {ob.name!r})" if ob.name is not None else f"objects.{i} (mesh)"
            if ob.file is not None:
                path = self._path(ob.file)
                try:
                    V, F, uv = load_mesh_file(path)
                except MeshError as e:
                    raise MeshError(f"{where}: {e}") from None
                what = f"mesh file {str(path)!r}"
            else:
                V, F, uv = ob.vertices_mm, ob.faces, ob.uv_mm
                what = f"{where}"
            try:
                _, keep = _mesh_triangles(np.asarray(V, float), np.asarray(F, np.int64), what)
            except MeshError as e:
                raise MeshError(f"{where}: {e}" if ob.file is not None else str(e)) from None
            scale = np.array(ob.scale if isinstance(ob.scale, tuple) else (ob.scale,) * 3, float)
            R = rotation_deg(ob.rotate_deg)
            Vw = (np.asarray(V, float) * scale) @ R.T + np.array(ob.translate_mm)
            Fk = np.asarray(F, np.int64)[keep]
            tri_v = Vw[Fk].reshape(-1, 9)
            if ob.uv == "file" and uv is None:
                raise MeshError(f"{where}: uv = 'file' but {what} has no texture coordinates")
            if uv is not None and ob.uv != "project":
                unit = ob.uv_unit_mm
                if unit is None:
                    tex = self._resolve(ob.texture)
                    unit = ((tex.size_u_mm, tex.size_v_mm) if tex.kind == "image" else
                            (tex.period_mm, tex.period_mm) if tex.kind == "noise" else (1.0, 1.0))
                tri_uv = (np.asarray(uv, float) * np.array(unit))[Fk].reshape(-1, 6)
            else:
                a, b = {"z": (0, 1), "y": (0, 2), "x": (1, 2)}[ob.project_axis]
                tri_uv = Vw[Fk][:, :, [a, b]].reshape(-1, 6)
            solid = ob.solid
            closed = _watertight(tri_v)
            if solid == "inside" and not closed:
                raise MeshError(f"{where}: solid = 'inside' needs a closed (watertight) mesh; {what} is open")
            self._meshes[i] = (tri_v, tri_uv, closed, _MeshGeometry(tri_v))

    def _build_parts(self) -> list[_Part]:
        parts = []
        for i, ob in enumerate(self.spec.objects):
            mo = ob.motion or Motion()
            vel = np.array(mo.velocity_mm_s) / 1000.0
            tvel = np.array(mo.texture_velocity_mm_s) / 1000.0
            omega = math.radians(mo.spin_deg_s) / 1000.0  # rad/ms
            mot = np.zeros(L.MOTION_WIDTH)
            mot[0:3], mot[3:5] = vel, tvel
            tex = self._resolve(ob.texture)
            try:
                parts += self._object_parts(i, ob, tex, mot, omega)
            except ValueError as e:
                if isinstance(e, GufError):
                    raise
                raise WorldError(f"objects.{i}: {e}") from None
        return parts

    def _object_parts(self, i, ob, tex, mot, omega) -> list[_Part]:
        k = ob.kind
        if k == "ground":
            g = _geom((0.0, 0.0, ob.height_mm), (0, 0, 1.0), (1.0, 0, 0), (0, 1.0, 0))
            return [_Part(L.K_PLANE, g, i, tex, mot)]
        if k == "plane":
            n, eu, ev = _frame(ob.normal, ob.u_axis, ob.v_axis)
            return [_Part(L.K_PLANE, _geom(ob.point_mm, n, eu, ev), i, tex, mot)]
        if k == "rect":
            n, eu, ev = _frame(ob.normal, ob.u_axis, ob.v_axis)
            return [_Part(L.K_RECT, _geom(ob.centre_mm, n, eu, ev, ob.size_mm[0] / 2, ob.size_mm[1] / 2), i, tex,
                          mot)]
        if k == "disc":
            n, eu, ev = _frame(ob.normal, ob.u_axis, ob.v_axis)
            return [_Part(L.K_DISC, _geom(ob.centre_mm, n, eu, ev, ob.radius_mm), i, tex, mot)]
        if k == "box":
            R = rotation_deg(ob.rotate_deg)
            ex, ey, ez = R[:, 0], R[:, 1], R[:, 2]
            c = np.array(ob.centre_mm)
            hx, hy, hz = (s / 2 for s in ob.size_mm)
            faces = {"front": (ex, hx, ey, ez, hy, hz), "back": (-ex, hx, ey, ez, hy, hz),
                     "left": (ey, hy, ex, ez, hx, hz), "right": (-ey, hy, ex, ez, hx, hz),
                     "top": (ez, hz, ex, ey, hx, hy), "bottom": (-ez, hz, ex, ey, hx, hy)}
            out = []
            for f in BOX_FACES:
                n, h, eu, ev, su, sv = faces[f]
                ref = getattr(ob.faces, f) if ob.faces is not None else None
                ftex = self._resolve(ref) if ref is not None else tex
                out.append(_Part(L.K_RECT, _geom(c + n * h, n, eu, ev, su, sv), i, ftex, mot))
            return out
        if k == "cylinder":
            n = np.asarray(ob.axis, float)
            eu = _perp_axis(n, ob.u_axis)
            ev = np.cross(n, eu)
            m = mot.copy()
            m[3] += ob.radius_mm * omega
            out = [_Part(L.K_CYLINDER, _geom(ob.base_mm, n, eu, ev, ob.radius_mm, ob.height_mm), i, tex, m)]
            ctex = self._resolve(ob.cap_texture) if ob.cap_texture is not None else tex
            for end in ob.cap_ends():
                o = np.array(ob.base_mm) + (n * ob.height_mm if end == "top" else 0.0)
                out.append(_Part(L.K_DISC, _geom(o, n, eu, ev, ob.radius_mm), i, ctex, mot))
            return out
        if k == "sphere":
            n = np.asarray(ob.axis, float)
            eu = _perp_axis(n, ob.u_axis)
            ev = np.cross(n, eu)
            m = mot.copy()
            m[3] += ob.radius_mm * omega
            return [_Part(L.K_SPHERE, _geom(ob.centre_mm, n, eu, ev, ob.radius_mm), i, tex, m)]
        # mesh: the identity frame at the origin
        g = _geom((0.0, 0.0, 0.0), (0, 0, 1.0), (1.0, 0, 0), (0, 1.0, 0))
        return [_Part(L.K_MESH, g, i, tex, mot, mesh=self._meshes[i])]

    # ----------------------------------------------------------- compiling
    def compile(self) -> L.WorldArrays:
        """The world as the renderer takes it (guf.vision.world.layout.WorldArrays; world frame, mm, ms, rad),
        computed once and cached."""
        if self._arrays is None:
            self._arrays = self._compile()
        return self._arrays

    def _compile(self) -> L.WorldArrays:
        from guf.vision.world.bvh import build_bvh

        mats: list = []
        mat_of: dict[int, int] = {}
        images: list[np.ndarray] = []
        panorama: list[bool] = []
        image_id: dict[int, int] = {}

        def img(tex):
            key = id(tex)
            if key not in image_id:
                image_id[key] = len(images)
                images.append(self._images[self._image_of[key]])
                panorama.append(tex.kind == "panorama")
            return image_id[key]

        rows = dict(kind=[], geom=[], int=[], mat=[], motion=[])
        tris, uvs, boxes, metas = [], [], [], []
        nt = nb = 0
        for p in self._parts:
            if id(p.mat) not in mat_of:
                mat_of[id(p.mat)] = len(mats)
                mats.append(p.mat)
            oi = np.zeros(L.INT_WIDTH, np.int64)
            if p.kind == L.K_MESH:
                tri_v, tri_uv = p.mesh[0], p.mesh[1]
                box, meta, order = build_bvh(tri_v)
                tris.append(tri_v[order])
                uvs.append(tri_uv[order])
                boxes.append(box)
                metas.append(meta)
                oi[:] = (nt, tri_v.shape[0], nb, box.shape[0])
                nt += tri_v.shape[0]
                nb += box.shape[0]
            rows["kind"].append(p.kind)
            rows["geom"].append(p.geom)
            rows["int"].append(oi)
            rows["mat"].append(mat_of[id(p.mat)])
            rows["motion"].append(p.motion)
        mat_kind, mat_mean, mat_par, comp_start, comps = [], [], [], [0], []
        for tex in mats:
            kind, mean, par, comp = self._material(tex, img)
            mat_kind.append(kind)
            mat_mean.append(mean)
            mat_par.append(par)
            comps.append(comp)
            comp_start.append(comp_start[-1] + comp.shape[0])
        bg = self.spec.world.background
        bg_par = np.zeros(L.BG_WIDTH)
        if bg.kind == "uniform":
            bg_kind, bg_par[0] = L.BG_UNIFORM, bg.luminance
        elif bg.kind == "sky":
            bg_kind = L.BG_SKY
            bg_par[0:4] = bg.horizon_luminance, bg.zenith_luminance, bg.below_luminance, bg.exponent
        else:
            bg_kind = L.BG_PANORAMA
            bg_par[0:4] = img(bg), math.radians(bg.yaw_deg), bg.gain, bg.offset
        if images:
            from guf.vision.world.textures import pack_images

            img_first, img_level, img_data = pack_images(images, panorama=panorama)
        else:
            img_first, img_level, img_data = L.empty_images()
        if tris:
            tri_v, tri_uv = np.vstack(tris), np.vstack(uvs)
            bvh_box, bvh_meta = np.vstack(boxes), np.vstack(metas)
        else:
            tri_v, tri_uv, bvh_box, bvh_meta = L.empty_mesh()
        n = len(rows["kind"])
        return L.WorldArrays(
            obj_kind=np.array(rows["kind"], np.int64), obj_geom=np.array(rows["geom"]).reshape(n, L.GEOM_WIDTH),
            obj_int=np.array(rows["int"], np.int64).reshape(n, L.INT_WIDTH),
            obj_mat=np.array(rows["mat"], np.int64), obj_motion=np.array(rows["motion"]).reshape(n, L.MOTION_WIDTH),
            mat_kind=np.array(mat_kind, np.int64), mat_mean=np.array(mat_mean, float),
            mat_par=np.array(mat_par).reshape(len(mats), L.MAT_WIDTH), mat_comp_start=np.array(comp_start, np.int64),
            comp=np.vstack(comps) if comps else np.zeros((0, 4)), img_first=img_first, img_level=img_level,
            img_data=img_data, tri_v=tri_v, tri_uv=tri_uv, bvh_box=bvh_box, bvh_meta=bvh_meta, bg_kind=bg_kind,
            bg_par=bg_par, luminance_range=self.luminance_range)

    def _material(self, tex, img) -> tuple[int, float, np.ndarray, np.ndarray]:
        par = np.zeros(L.MAT_WIDTH)
        none = np.zeros((0, 4))
        k = tex.kind
        if k == "uniform":
            return L.M_UNIFORM, tex.mean_luminance, par, none
        if k in ("sines", "noise-sines"):
            st = tex.scene_texture()
            return L.M_SINES, st.mean_luminance, par, st.components().reshape(-1, 4)
        if k == "checker":
            su, sv = tex.sizes_mm()
            par[0:5] = su, sv, tex.contrast, tex.phase_u_deg / 360.0, tex.phase_v_deg / 360.0
            return L.M_CHECKER, tex.mean_luminance, par, none
        if k == "square":
            par[0:4] = tex.period_mm, math.radians(tex.angle_deg), tex.contrast, tex.phase_deg / 360.0
            return L.M_SQUARE, tex.mean_luminance, par, none
        I = self._images[self._image_of[id(tex)]]
        if k == "noise":
            par[0:7] = img(tex), tex.period_mm, tex.period_mm, 1.0, 0.0, 0.0, 0.0
            return L.M_IMAGE, float(I.mean()), par, none
        par[0:7] = (img(tex), tex.size_u_mm, tex.size_v_mm, tex.gain, tex.offset, tex.phase_u_deg / 360.0,
                    tex.phase_v_deg / 360.0)
        return L.M_IMAGE, tex.offset + tex.gain * float(I.mean()), par, none

    def _texture_range(self, tex) -> tuple[float, float]:
        k = tex.kind
        if k == "uniform":
            return tex.mean_luminance, tex.mean_luminance
        if k in ("sines", "noise-sines"):
            st = tex.scene_texture()
            a = st.amplitude
            return st.mean_luminance - a, st.mean_luminance + a
        if k in ("checker", "square"):
            return tex.mean_luminance * (1 - tex.contrast), tex.mean_luminance * (1 + tex.contrast)
        I = self._images[self._image_of[id(tex)]]
        lo, hi = float(I.min()), float(I.max())
        if k == "noise":
            return lo, hi
        a, b = tex.offset + tex.gain * lo, tex.offset + tex.gain * hi
        return min(a, b), max(a, b)

    @property
    def luminance_range(self) -> tuple[float, float]:
        """(lo, hi): the luminances the world's surfaces (the textures objects use) and its background can show
        (sines: mean +- the sum of |amplitudes|; checker, square: mean (1 +- contrast); images: offset + gain
        [min, max]; the sky: its extremes)."""
        los, his = [], []
        seen = set()
        for p in self._parts:
            if id(p.mat) in seen:
                continue
            seen.add(id(p.mat))
            lo, hi = self._texture_range(p.mat)
            los.append(lo)
            his.append(hi)
        bg = self.spec.world.background
        if bg.kind == "uniform":
            b = (bg.luminance,)
        elif bg.kind == "sky":
            b = (bg.horizon_luminance, bg.zenith_luminance, bg.below_luminance)
        else:
            I = self._images[self._image_of[id(bg)]]
            b = (bg.offset + bg.gain * float(I.min()), bg.offset + bg.gain * float(I.max()))
        los.append(min(b))
        his.append(max(b))
        return float(min(los)), float(max(his))

    # ----------------------------------------------------------- poses
    def surface_distance(self, P, max_mm: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """(distance (n,), object (n,)) of the points P (n, 3) (world mm) to the nearest surface at time 0 and
        the index of its object in ``spec.objects`` (-1 with no object); mesh distances exact below ``max_mm``
        (brute force over the triangles near each point)."""
        P = np.asarray(P, float).reshape(-1, 3)
        best = np.full(P.shape[0], np.inf)
        who = np.full(P.shape[0], -1, np.int64)
        for p in self._parts:
            d = self._part_distance(p, P, max_mm)
            m = d < best
            best[m], who[m] = d[m], p.obj
        return best, who

    @staticmethod
    def _part_distance(p: _Part, P: np.ndarray, max_mm: float) -> np.ndarray:
        g = p.geom
        if p.kind == L.K_MESH:
            return p.mesh[3].distance(P, max_mm)
        W = P - g[0:3]
        n, eu, ev = g[3:6], g[6:9], g[9:12]
        a, b, c = W @ eu, W @ ev, W @ n
        if p.kind == L.K_PLANE:
            return np.abs(c)
        if p.kind == L.K_RECT:
            da, db = np.maximum(np.abs(a) - g[12], 0.0), np.maximum(np.abs(b) - g[13], 0.0)
            return np.sqrt(c * c + da * da + db * db)
        if p.kind == L.K_DISC:
            dr = np.maximum(np.hypot(a, b) - g[12], 0.0)
            return np.sqrt(c * c + dr * dr)
        if p.kind == L.K_CYLINDER:
            dh = c - np.clip(c, 0.0, g[13])
            return np.sqrt((np.hypot(a, b) - g[12]) ** 2 + dh * dh)
        return np.abs(np.linalg.norm(W, axis=1) - g[12])

    def _solid_of(self, i: int) -> str:
        """The effective solid side of object i: 'inside', 'outside', 'below' or 'none'."""
        ob = self.spec.objects[i]
        s = ob.solid
        if s != "auto":
            return s
        if ob.kind in ("box", "sphere", "ground"):
            return "inside"
        if ob.kind == "cylinder":
            return "inside" if len(ob.cap_ends()) == 2 else "none"
        if ob.kind == "mesh":
            return "inside" if self._meshes[i][2] else "none"
        return "none"

    def _inside(self, i: int, P: np.ndarray) -> np.ndarray:
        """(n,) True where P is inside object i's volume (its half-space, its below for a terrain)."""
        ob = self.spec.objects[i]
        if ob.kind in ("plane", "ground"):
            g = next(p.geom for p in self._parts if p.obj == i)
            return (P - g[0:3]) @ g[3:6] < 0.0
        if ob.kind == "box":
            R = rotation_deg(ob.rotate_deg)
            q = (P - np.array(ob.centre_mm)) @ R
            return np.all(np.abs(q) < np.array(ob.size_mm) / 2, axis=1)
        if ob.kind == "sphere":
            return np.linalg.norm(P - np.array(ob.centre_mm), axis=1) < ob.radius_mm
        if ob.kind == "cylinder":
            n = np.asarray(ob.axis, float)
            W = P - np.array(ob.base_mm)
            h = W @ n
            r = np.linalg.norm(W - h[:, None] * n, axis=1)
            return (r < ob.radius_mm) & (h > 0.0) & (h < ob.height_mm)
        if ob.kind == "mesh":
            return self._meshes[i][3].crossings_up(P) % 2 == 1
        return np.zeros(P.shape[0], bool)

    def solid_mask(self, P) -> tuple[np.ndarray, np.ndarray]:
        """(in_solid (n,) bool, object (n,) the first solid object holding each point, -1 if none) of the points
        P (n, 3) (world mm) at time 0."""
        P = np.asarray(P, float).reshape(-1, 3)
        hit = np.full(P.shape[0], -1, np.int64)
        for i in range(len(self.spec.objects)):
            s = self._solid_of(i)
            if s == "none":
                continue
            todo = hit < 0
            if not todo.any():
                break
            ins = self._inside(i, P[todo])
            m = ins if s in ("inside", "below") else ~ins
            idx = np.nonzero(todo)[0][m]
            hit[idx] = i
        return hit >= 0, hit

    def in_free_boxes(self, P) -> np.ndarray:
        """(n,) True where the points P (n, 3) lie in a box of the free space."""
        P = np.asarray(P, float).reshape(-1, 3)
        m = np.zeros(P.shape[0], bool)
        for lo, hi in self.free_space.box_list():
            m |= np.all((P >= lo) & (P <= hi), axis=1)
        return m

    def free_mask(self, P, clearance_mm: float | None = None) -> np.ndarray:
        """(n,) True where the points P (n, 3) are free poses: in the free space, in no solid, and farther than
        the clearance (default the world's) from every surface."""
        P = np.asarray(P, float).reshape(-1, 3)
        c = self.free_space.clearance_mm if clearance_mm is None else float(clearance_mm)
        ok = self.in_free_boxes(P) & np.all(np.isfinite(P), axis=1)
        if ok.any():
            idx = np.nonzero(ok)[0]
            solid, _ = self.solid_mask(P[idx])
            idx2 = idx[~solid]
            ok[idx[solid]] = False
            if idx2.size and c > 0:
                d, _ = self.surface_distance(P[idx2], max_mm=c)
                ok[idx2[d < c]] = False
        return ok

    def check_pose(self, p_mm, clearance_mm: float | None = None) -> None:
        """Raise PoseError (one line) unless the eye position p_mm (3,) (world mm) is a free pose: inside no solid
        ("eye at (x, y, z) mm is inside box 'post' of world 'W'"), in the free space, and farther than the
        clearance (default the world's free_space.clearance_mm) from every surface ("within 3.2 mm of
        'floor'")."""
        p = np.asarray(p_mm, float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise PoseError(f"eye position must be 3 finite numbers (mm), got {p_mm!r}")
        at = f"eye at ({p[0]:g}, {p[1]:g}, {p[2]:g}) mm"
        c = self.free_space.clearance_mm if clearance_mm is None else float(clearance_mm)
        solid, who = self.solid_mask(p[None])
        if solid[0]:
            i = int(who[0])
            ob = self.spec.objects[i]
            s = self._solid_of(i)
            where = {"inside": "inside", "outside": "outside", "below": "below"}[s]
            if ob.kind == "plane" and s == "inside":
                nz = next(q.geom[5] for q in self._parts if q.obj == i)
                where = "below" if nz > 0.5 else ("above" if nz < -0.5 else "behind")
            if ob.kind == "ground" and s == "inside":
                where = "below"
            extra = " (the free space is inside it)" if s == "outside" else ""
            raise PoseError(f"{at} is {where} {ob.kind} {object_name(ob, i)!r} of world {self.name!r}{extra}")
        if not self.in_free_boxes(p[None])[0]:
            raise PoseError(f"{at} is outside the free space of world {self.name!r} ({self.free_space.describe()})")
        if c > 0:
            d, who = self.surface_distance(p[None], max_mm=c)
            if d[0] < c:
                i = int(who[0])
                raise PoseError(f"{at} is within {d[0]:.2g} mm of {object_name(self.spec.objects[i], i)!r} "
                                f"(clearance {c:g} mm) in world {self.name!r}")

    def first_outside(self, points_mm) -> tuple[int, str]:
        """The first of the points (n, 3) (world mm) that is not a free pose (clearance 0: inside a solid or
        outside the free space, at time 0), and where it is ("inside box 'crate' of world 'room'"), or (-1, "")
        when every point is free (the closed loop's monitor: the interface of guf.vision.scene.Scene)."""
        P = np.asarray(points_mm, float).reshape(-1, 3)
        ok = self.free_mask(P, clearance_mm=0.0)
        if ok.all():
            return -1, ""
        i = int(np.argmin(ok))
        try:
            self.check_pose(P[i], clearance_mm=0.0)
        except PoseError as e:
            return i, str(e).split(" mm is ", 1)[-1]
        return i, f"outside the free space of world {self.name!r}"

    def _candidates(self, rng, n) -> np.ndarray:
        """n points uniform in the union of the free boxes."""
        boxes = self.free_space.box_list()
        vol = np.array([np.prod(hi - lo) for lo, hi in boxes])
        out = []
        got = 0
        while got < n:
            k = rng.choice(len(boxes), size=n, p=vol / vol.sum())
            lo = np.array([boxes[j][0] for j in k])
            hi = np.array([boxes[j][1] for j in k])
            P = lo + (hi - lo) * rng.random((n, 3))
            if len(boxes) > 1:  # uniform over the union: keep a point with probability 1 / (boxes holding it)
                cover = sum(np.all((P >= a) & (P <= b), axis=1).astype(int) for a, b in boxes)
                P = P[rng.random(n) * cover < 1.0]
            out.append(P)
            got += P.shape[0]
        return np.vstack(out)[:n]

    def _free_points(self, n: int, rng) -> np.ndarray:
        out, got, tried = [], 0, 0
        while got < n:
            if tried >= self.MAX_TRIES:
                raise WorldError(f"{self.source}: no free pose found in world {self.name!r} after {tried} tries: "
                                 f"its free space {self.free_space.describe()} lies inside solids or within "
                                 f"clearance_mm = {self.free_space.clearance_mm:g} of surfaces")
            m = max(self.BATCH, 2 * (n - got))
            P = self._candidates(rng, m)
            tried += m
            P = P[self.free_mask(P)]
            out.append(P)
            got += P.shape[0]
        return np.vstack(out)[:n]

    def _check_room(self) -> None:
        """WorldError unless some of the free space is free (a few thousand seeded candidates)."""
        rng = np.random.default_rng(0)
        for _ in range(8):
            if self.free_mask(self._candidates(rng, self.BATCH)).any():
                return
        raise WorldError(f"{self.source}: the free space of world {self.name!r} ({self.free_space.describe()}) "
                         f"has no room: every one of {8 * self.BATCH} points tried is inside a solid or within "
                         f"clearance_mm = {self.free_space.clearance_mm:g} of a surface")

    def random_poses(self, n: int, seed: int, max_tilt_deg: float = 60.0) -> tuple[np.ndarray, np.ndarray]:
        """n random eye poses (positions (n, 3) world mm, R_WE (n, 3, 3)), reproducible from ``seed``: positions
        uniform in the free space, those inside a solid or nearer than the clearance to a surface rejected;
        heading uniform in [-180, 180) deg, roll and pitch uniform in +-max_tilt_deg; R_WE = Rz(yaw) Ry(pitch)
        Rx(roll) (guf.vision.eye.attitude_from_angles). WorldError when no free pose is found after
        MAX_TRIES candidates."""
        from guf.vision.eye import attitude_from_angles

        n = int(n)
        if n < 0:
            raise WorldError(f"the number of poses must be >= 0, got {n}")
        if not (math.isfinite(max_tilt_deg) and 0.0 <= max_tilt_deg <= 180.0):
            raise WorldError(f"max_tilt_deg must lie in [0, 180], got {max_tilt_deg!r}")
        rng = np.random.default_rng(seed)
        P = self._free_points(n, rng) if n else np.zeros((0, 3))
        yaw = rng.uniform(-math.pi, math.pi, n)
        t = math.radians(max_tilt_deg)
        pitch = rng.uniform(-t, t, n)
        roll = rng.uniform(-t, t, n)
        R = np.array([attitude_from_angles(a, b, c) for a, b, c in zip(yaw, pitch, roll)]).reshape(n, 3, 3)
        return P, R

    def summary(self) -> str:
        """One line: objects (surfaces), triangles, images, luminance range, free space."""
        A = self.compile()
        lo, hi = self.luminance_range
        def count(n, what):
            return f"{n} {what}" + ("" if n == 1 else "s")

        return (f"valid world {self.name!r}: {count(self.n_objects, 'object')} ({count(A.obj_kind.shape[0], 'surface')}"
                f"), {count(A.tri_v.shape[0], 'triangle')}, {count(A.img_first.shape[0] - 1, 'image')}, luminance "
                f"range {lo:.3g}..{hi:.3g}, free space {self.free_space.describe()} (clearance "
                f"{self.free_space.clearance_mm:g} mm)")


_DEFAULT_TEXTURE = UniformTexture(kind="uniform", mean_luminance=0.5)


# ---------------------------------------------------------------------- today's scenes as worlds
#: world_from_scene's free space where a scene is open: +-OPEN_MM along x and y, OPEN_HEIGHT_MM above a floor
#: (below a ceiling) when the other is missing (choices: the closed loop flies at 60 mm)
OPEN_MM = 1000.0
OPEN_HEIGHT_MM = 200.0


def _scene_texture_data(t: _scene.Texture) -> dict:
    d = {"kind": "sines", "mean_luminance": float(t.mean_luminance),
         "gratings": [{"wavelength_mm": float(g.wavelength_mm), "angle_deg": float(g.angle_deg),
                       "contrast": float(g.contrast), "phase_deg": float(g.phase_deg)} for g in t.gratings],
         "square_harmonics": int(t.square_harmonics)}
    if t.noise is not None:
        nz = t.noise
        d["noise"] = {"seed": int(nz.seed), "contrast_rms": float(nz.contrast_rms),
                      "wavelength_min_mm": float(nz.wavelength_min_mm),
                      "wavelength_max_mm": float(nz.wavelength_max_mm), "n_components": int(nz.n_components)}
    return d


def _scene_free_box(sc: _scene.Scene) -> tuple[list, list]:
    lo = [-np.inf] * 3
    hi = [np.inf] * 3
    for s in sc.surfaces:
        if isinstance(s, _scene.Plane):
            n = np.asarray(s.normal)
            ax = int(np.argmax(np.abs(n)))
            if abs(abs(n[ax]) - 1.0) > 1e-12:
                continue
            bound = s.offset_mm / n[ax]
            if n[ax] > 0:
                lo[ax] = max(lo[ax], bound)
            else:
                hi[ax] = min(hi[ax], bound)
        else:
            for ax in range(2):
                lo[ax] = max(lo[ax], s.centre_mm[ax] - s.radius_mm)
                hi[ax] = min(hi[ax], s.centre_mm[ax] + s.radius_mm)
    for ax in range(2):
        lo[ax] = -OPEN_MM if not math.isfinite(lo[ax]) else lo[ax]
        hi[ax] = OPEN_MM if not math.isfinite(hi[ax]) else hi[ax]
    if not math.isfinite(lo[2]) and not math.isfinite(hi[2]):
        lo[2], hi[2] = -OPEN_HEIGHT_MM, OPEN_HEIGHT_MM
    elif not math.isfinite(hi[2]):
        hi[2] = lo[2] + OPEN_HEIGHT_MM
    elif not math.isfinite(lo[2]):
        lo[2] = hi[2] - OPEN_HEIGHT_MM
    return [float(x) for x in lo], [float(x) for x in hi]


def scene_world_data(sc: _scene.Scene, free_space: dict | None = None, name: str | None = None,
                     description: str | None = None) -> dict:
    """The world data (a TOML-ready dict) of a guf.vision.scene.Scene: each Plane an infinite plane through
    normal * offset with the scene's normal, u and v axes (solid behind it), each Cylinder an unbounded vertical
    cylinder from z = 0 (v = z, u = R * azimuth from +x towards +y; solid outside it), each texture a ``sines``
    texture whose rows are the scene texture's ``components()``, the background uniform. ``free_space``: the
    FreeSpace table (default: the box the scene's axis-aligned planes and cylinders bound, open sides
    +-OPEN_MM along x and y and OPEN_HEIGHT_MM above a floor; clearance 10 mm)."""
    if not isinstance(sc, _scene.Scene):
        raise WorldError(f"world_from_scene takes a guf.vision.scene.Scene, got {type(sc).__name__}")
    objects = []
    for s in sc.surfaces:
        if isinstance(s, _scene.Plane):
            n = np.asarray(s.normal, float)
            objects.append({"kind": "plane", "name": s.name, "point_mm": [float(x) + 0.0 for x in n * s.offset_mm],
                            "normal": list(s.normal), "u_axis": list(s.u_axis), "v_axis": list(s.v_axis),
                            "solid": "inside", "texture": _scene_texture_data(s.texture)})
        else:
            objects.append({"kind": "cylinder", "name": s.name, "base_mm": [*s.centre_mm, 0.0],
                            "axis": [0.0, 0.0, 1.0], "u_axis": [1.0, 0.0, 0.0], "radius_mm": float(s.radius_mm),
                            "height_mm": math.inf, "solid": "outside", "texture": _scene_texture_data(s.texture)})
    if free_space is None:
        lo, hi = _scene_free_box(sc)
        free_space = {"min_mm": lo, "max_mm": hi, "clearance_mm": 10.0}
    return {"world": {"name": name or sc.name,
                      "description": description if description is not None else
                      f"guf.vision.scene's {sc.name!r} as a world (guf.vision.world.spec.world_from_scene)",
                      "background": {"kind": "uniform", "luminance": float(sc.background_luminance)},
                      "free_space": free_space},
            "objects": objects}


def world_from_scene(sc: _scene.Scene, free_space: dict | None = None, name: str | None = None) -> World:
    """Today's scene (a convex room of infinite planes with sinusoid textures and vertical cylinders) as a
    :class:`World` that compiles to exactly its textures and geometry (:func:`scene_world_data`)."""
    return world_from_data(scene_world_data(sc, free_space, name), source=f"scene {sc.name!r}")
