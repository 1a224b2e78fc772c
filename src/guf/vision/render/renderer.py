"""The receptor renderer of one eye in one scene: which rule renders a frame, and the rules put together.

The rules (each a module of this package, each an object with ``covers(scene, pose)`` and ``render``):

* ``table`` (guf.vision.render.table.CorridorTable): tables of the adaptive soft rule over the
  cross-section of an x-invariant scene of planes, for the head level and heading +x: fast and accurate;
* ``soft`` (guf.vision.render.soft.AdaptiveSoft): the adaptive soft-edge rule, scenes of planes, any
  attitude: accurate, slow;
* ``rings`` (:class:`SplitRule`): the ring rule (guf.vision.render.rings) with the stripe-exact rule
  (guf.vision.render.stripe) on the components it takes: any scene, any pose: fast, approximate.

:func:`choose` is the one place that decides between them, for a render method (:data:`METHODS`) when a
:class:`Renderer` is built (pose None) and per frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from guf.errors import GufError
from guf.vision.eye import Eye
from guf.vision.render.rings import DEFAULT_PREFILTER_FRACTION, DEFAULT_RINGS, RingRule
from guf.vision.render.soft import MAX_COMPONENTS, AdaptiveSoft
from guf.vision.render.stripe import StripeRule, boundary_pairs
from guf.vision.render.table import CorridorTable, layout_of
from guf.vision.scene import KIND_CYLINDER, Scene, SceneArrays, same_arrays

#: the renderer's method, part of cached calibrations' keys (guf.vision.calibrate)
METHOD_TAG = "table-v1+soft-v1+rings-v1+stripe-v1+world-v3"
#: auto (default): the soft-rule tables where they apply (guf.vision.render.table), else world;
#: table: the same, but a scene the tables do not cover is an error; world: the ray-casting renderer of any
#: pose in any world (guf.vision.world.render), at every pose; soft: the adaptive soft rule
#: (guf.vision.render.soft) at every pose (accurate, slow); rings, stripe: the fast approximate rules
METHODS = ("auto", "table", "world", "soft", "rings", "stripe")


def choose(scene, pose, method: str, table: CorridorTable | None = None) -> str:
    """The rule that renders ``scene`` from ``pose`` by the render method ``method`` (:data:`METHODS`):
    "table", "world", "soft" or "rings" (:class:`SplitRule`).

    scene: a Scene or its SceneArrays; pose: (p_W (3,) mm, R_WE (3, 3)), or None for the rule a Renderer
    builds (before any frame); table: the scene's table once built.

    * auto, table: the table where it covers the scene and the pose (a scene of planes along x; per frame:
      head level heading +x, inside the table's grid), else world (auto) or rings (table); with "table" a
      scene the tables do not cover is an error;
    * world: the ray-casting renderer (guf.vision.world.render.WorldRenderer), every pose;
    * soft: the adaptive soft rule (a scene of planes with at most MAX_COMPONENTS texture components, else
      an error), every pose;
    * rings, stripe: rings (with "stripe" the stripe-exact rule takes every plane component as well).
    """
    if method not in METHODS:
        raise GufError(f"unknown render method {method!r}: choose one of {', '.join(METHODS)}")
    if method == "world":
        return "world"
    if method in ("auto", "table"):
        fallback = "world" if method == "auto" else "rings"
        if pose is not None:
            return "table" if table is not None and table.covers(scene, pose) else fallback
        if layout_of(_arrays(scene)) is not None:
            return "table"
        if method == "table":
            raise GufError(f"render method 'table': scene {_name(scene)!r} is not made of planes along x (a floor, "
                           "optionally a ceiling, two walls or none; use 'auto', 'world', 'soft' or 'rings')")
        return "world"
    if method == "soft":
        if not AdaptiveSoft.covers(_arrays(scene), pose):
            raise GufError(f"render method 'soft' covers scenes of planes with at most {MAX_COMPONENTS} "
                           f"texture components; scene {_name(scene)!r} is not one")
        return "soft"
    return "rings"


def _arrays(scene) -> SceneArrays:
    return scene if isinstance(scene, SceneArrays) else scene.arrays()


def _name(scene) -> str:
    return getattr(scene, "name", "?")


def split_components(sc: SceneArrays, stripe_mask: np.ndarray) -> tuple[SceneArrays, SceneArrays]:
    """(rest, stripe): the scene without the masked components, and the masked components alone on surfaces
    whose mean luminance is the background (so that rendering it adds texture only)."""
    keep, take, s_keep, s_take = [], [], [0], [0]
    for i in range(sc.kind.size):
        rows = np.arange(sc.comp_start[i], sc.comp_start[i + 1])
        keep += list(rows[~stripe_mask[rows]])
        take += list(rows[stripe_mask[rows]])
        s_keep.append(len(keep))
        s_take.append(len(take))
    rest = SceneArrays(sc.kind, sc.geom, sc.mean, np.array(s_keep, np.int64),
                       np.ascontiguousarray(sc.comp[keep].reshape(-1, 4)), sc.background)
    stripe = SceneArrays(sc.kind, sc.geom, np.full(sc.kind.size, sc.background), np.array(s_take, np.int64),
                         np.ascontiguousarray(sc.comp[take].reshape(-1, 4)), sc.background)
    return rest, stripe


def stripe_components(sc: SceneArrays, method: str) -> np.ndarray:
    """Components (bool (C,)) rendered by the stripe-exact rule (guf.vision.render.stripe): a cylinder's
    vertical stripes always; with method="stripe" also every plane component."""
    mask = np.zeros(sc.comp.shape[0], bool)
    for i in range(sc.kind.size):
        rows = slice(sc.comp_start[i], sc.comp_start[i + 1])
        if sc.kind[i] == KIND_CYLINDER:
            mask[rows] = sc.comp[rows, 1] == 0.0
        elif method == "stripe":
            mask[rows] = True
    return mask


@dataclass(frozen=True, eq=False)
class SplitRule:
    """The ring rule on a scene without the components the stripe-exact rule takes, plus the stripe-exact
    rule on those (:func:`stripe_components`); the two parts are summed. ``arrays`` is the whole scene,
    ``ring_arrays`` and ``stripe_arrays`` its two parts (stripe_arrays, stripe and stripe_pairs None when
    the stripe rule has nothing to do)."""

    arrays: SceneArrays
    rings: RingRule
    ring_arrays: SceneArrays
    stripe: StripeRule | None = None
    stripe_arrays: SceneArrays | None = None
    stripe_pairs: np.ndarray | None = None

    @classmethod
    def of(cls, eye: Eye, arrays: SceneArrays, method: str = "rings", rings=DEFAULT_RINGS,
           prefilter_fraction: float = DEFAULT_PREFILTER_FRACTION) -> "SplitRule":
        """The rule of ``eye`` in the scene ``arrays``; method "stripe" gives every plane component to the
        stripe rule as well; rings, prefilter_fraction: the ring rule's quadrature (RingRule.of)."""
        rest, stripe = split_components(arrays, stripe_components(arrays, method))
        ring = RingRule.of(eye, rings, prefilter_fraction)
        if stripe.comp.shape[0] == 0:
            return cls(arrays, ring, rest)
        return cls(arrays, ring, rest, StripeRule.of(eye), stripe, boundary_pairs(stripe))

    def covers(self, scene: SceneArrays, pose=None) -> bool:
        """True for its own scene, from any pose (p_W (3,) mm, R_WE (3, 3))."""
        return same_arrays(scene, self.arrays)

    def ring_args(self) -> tuple:
        """RingRule.kernel_args of the ring part: ((dirs_E, weights, s2), (scene arrays))."""
        return self.rings.kernel_args(self.ring_arrays)

    def stripe_args(self) -> tuple:
        """StripeRule.kernel_args of the stripe part (the stripe part must exist)."""
        return self.stripe.kernel_args(self.stripe_arrays, self.stripe_pairs)

    def render(self, p_W_mm, R_WE, out: np.ndarray) -> np.ndarray:
        """Receptor values (n,) into out: p_W_mm (3,) mm and R_WE (3, 3) contiguous float arrays."""
        self.rings.render(self.ring_arrays, p_W_mm, R_WE, out)
        if self.stripe_arrays is not None:
            extra = self.stripe.render(self.stripe_arrays, p_W_mm, R_WE, np.empty(out.shape[0]), self.stripe_pairs)
            out += extra - self.stripe_arrays.background
        return out

    def render_reference(self, p_W_mm, R_WE) -> np.ndarray:
        """Receptor values (n,): the sum of the two rules' numpy twins."""
        v = self.rings.render_reference(self.ring_arrays, p_W_mm, R_WE)
        if self.stripe_arrays is not None:
            v = v + self.stripe.render_reference(self.stripe_arrays, p_W_mm, R_WE) - self.stripe_arrays.background
        return v


def world_renderer(eye: Eye, scene):
    """The ray-casting renderer (guf.vision.world.render.WorldRenderer) of ``eye`` in ``scene``: a Scene made a
    world (guf.vision.world.spec.world_from_scene)."""
    from guf.vision.world.render import WorldRenderer
    from guf.vision.world.spec import world_from_scene

    return WorldRenderer(eye, world_from_scene(scene))


@njit(cache=True)
def pose_clear(kind, geom, p):
    """True if the point p (3,) is finite and strictly inside every plane's and cylinder's free space
    (the compiled fast path of Scene.check_pose, which names the problem when this is False)."""
    for k in range(3):
        if not np.isfinite(p[k]):
            return False
    for i in range(kind.shape[0]):
        if kind[i] == 0:
            if p[0] * geom[i, 0] + p[1] * geom[i, 1] + p[2] * geom[i, 2] - geom[i, 3] <= 0.0:
                return False
        elif math.hypot(p[0] - geom[i, 0], p[1] - geom[i, 1]) >= geom[i, 2]:
            return False
    return True


@dataclass(frozen=True, eq=False)
class Renderer:
    """Receptor renderer of one eye in one scene (parameters, and the table's lazily filled cache).

    ``render(p_W_mm, R_WE)`` returns the receptor values (n,) for the eye at p_W_mm (3,) mm (world)
    with eye-to-world rotation R_WE (3, 3); see guf.vision.eye.eye_rotation. Each frame goes to the rule
    :func:`choose` picks for the method: ``table`` (CorridorTable, None where the method or the scene has
    none), ``world`` (guf.vision.world.render.WorldRenderer of the scene as a world, built for "world" and
    for "auto", where it is the fallback, when it is first needed), ``soft`` (AdaptiveSoft, None unless
    method="soft") or ``rings`` (SplitRule, always built). ``arrays`` is the whole scene.
    """

    eye: Eye
    scene: Scene
    arrays: SceneArrays
    method: str
    rings: SplitRule
    table: CorridorTable | None = None
    soft: AdaptiveSoft | None = None
    world: object = None

    @classmethod
    def of(cls, eye: Eye, scene: Scene, rings=DEFAULT_RINGS,
           prefilter_fraction: float = DEFAULT_PREFILTER_FRACTION, method: str = "auto",
           table_cache: bool = True, workers: int | None = None) -> "Renderer":
        """method: see METHODS. The table (auto, table) is filled lazily and kept in $GUF_CACHE_DIR
        (``table_cache=False``: memory only) by ``workers`` threads (default: every core). A world
        (guf.vision.world.spec.World) for ``scene`` gives its :class:`WorldSceneRenderer` (methods auto, world)."""
        if not hasattr(scene, "arrays"):
            return WorldSceneRenderer.of(eye, scene, method)
        rule = choose(scene, None, method)
        a = scene.arrays()
        table = CorridorTable(eye, a, cache=table_cache, workers=workers) if rule == "table" else None
        soft = AdaptiveSoft.of(eye) if rule == "soft" else None
        world = world_renderer(eye, scene) if rule == "world" else None
        return cls(eye, scene, a, method, SplitRule.of(eye, a, method, rings, prefilter_fraction), table, soft, world)

    def render(self, p_W_mm, R_WE, check: bool = True, out: np.ndarray | None = None,
               time_ms: float = 0.0) -> np.ndarray:
        """Receptor values (n,) into out (default: a new array); check: raise PoseError (naming the
        surface) unless p_W_mm is inside the scene; time_ms: the frame's time (a scene is still)."""
        p = np.ascontiguousarray(p_W_mm, dtype=float)
        if check and not (p.shape == (3,) and pose_clear(self.arrays.kind, self.arrays.geom, p)):
            self.scene.check_pose(p)  # the slow path names the problem (and passes the rare pose on a margin)
        R = np.ascontiguousarray(R_WE, dtype=float)
        out = np.empty(self.eye.n_receptors) if out is None else out
        rule = choose(self.arrays, (p, R), self.method, self.table)
        if rule == "table":
            return self.table.render(p, out)
        if rule == "soft":
            return self.soft.render(self.arrays, p, R, out)
        if rule == "world":
            if self.world is None:
                object.__setattr__(self, "world", world_renderer(self.eye, self.scene))
            return self.world.render(p, R, out=out)
        return self.rings.render(p, R, out)

    def render_reference(self, p_W_mm, R_WE) -> np.ndarray:
        """The numpy twin of the fallback rules (rings and stripe; the table and the soft rule have their
        own twins in guf.vision.render.soft)."""
        return self.rings.render_reference(p_W_mm, R_WE)


@dataclass(frozen=True, eq=False)
class WorldSceneRenderer:
    """The receptor renderer of one eye in a world (guf.vision.world.spec.World): every frame by the ray-casting
    renderer (guf.vision.world.render.WorldRenderer), with the interface of :class:`Renderer`."""

    eye: Eye
    scene: object
    method: str
    world: object

    @classmethod
    def of(cls, eye: Eye, world, method: str = "auto") -> "WorldSceneRenderer":
        """The renderer of ``eye`` in ``world``; method "auto" or "world" (the others render named scenes)."""
        from guf.vision.world.render import WorldRenderer

        if method not in ("auto", "world"):
            raise GufError(f"render method {method!r} renders named scenes; world {world.name!r} is rendered by "
                           "'world' (or 'auto')")
        return cls(eye, world, "world", WorldRenderer(eye, world))

    def render(self, p_W_mm, R_WE, check: bool = True, out: np.ndarray | None = None,
               time_ms: float = 0.0) -> np.ndarray:
        """Receptor values (n,) into out (default: a new array) at time_ms (moving objects); check: raise
        PoseError (naming the surface) unless p_W_mm is a free pose of the world (inside no solid, in its free
        space)."""
        p = np.ascontiguousarray(p_W_mm, dtype=float)
        if check:
            self.scene.check_pose(p, clearance_mm=0.0)
        return self.world.render(p, R_WE, time_ms, out=out)
