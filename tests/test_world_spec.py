"""Worlds as data (issue 17): the world file format (guf.vision.world.spec), the presets
(guf.vision.world.presets) and `guf config check` on a world file.

Every preset compiles to the layout's arrays (guf.vision.world.layout); the shipped TOML presets compile to
the Python presets' arrays; today's scenes compile to their own textures and geometry; every bad world is one
line naming the problem; random poses are reproducible, free and within their tilt; OBJ, PLY and STL files of
one mesh load to the same triangles."""

import math
import textwrap

import numpy as np
import pytest
from click.testing import CliRunner

from guf.errors import GufError
from guf.vision import scene as S
from guf.vision.world import layout as L
from guf.vision.world.presets import PRESETS, TOML_PRESETS, preset_file, preset_toml, preset_world
from guf.vision.world.spec import (MeshError, PoseError, WorldError, load_world, loads_world, world_from_data,
                                   world_from_scene)

ARRAY_FIELDS = ("obj_kind", "obj_geom", "obj_int", "obj_mat", "obj_motion", "mat_kind", "mat_mean", "mat_par",
                "mat_comp_start", "comp", "img_first", "img_level", "img_data", "tri_v", "tri_uv", "bvh_box",
                "bvh_meta", "bg_par")

HEAD = """
[world]
name = "w"
[world.free_space]
min_mm = [-100, -100, 0]
max_mm = [100, 100, 100]
"""


@pytest.fixture(scope="module")
def presets():
    return {name: preset_world(name) for name in PRESETS}


def same_arrays(a, b) -> list[str]:
    """The fields in which two WorldArrays differ."""
    bad = [f for f in ARRAY_FIELDS if not (getattr(a, f).shape == getattr(b, f).shape
                                           and getattr(a, f).dtype == getattr(b, f).dtype
                                           and np.array_equal(getattr(a, f), getattr(b, f)))]
    if a.bg_kind != b.bg_kind:
        bad.append("bg_kind")
    if tuple(a.luminance_range) != tuple(b.luminance_range):
        bad.append("luminance_range")
    return bad


def check_layout(A: L.WorldArrays) -> None:
    """The arrays follow guf.vision.world.layout: shapes, dtypes, frames, indices."""
    n, m = A.obj_kind.shape[0], A.mat_kind.shape[0]
    assert n >= 1 and m >= 1
    for f, dt in (("obj_kind", np.int64), ("obj_int", np.int64), ("obj_mat", np.int64), ("mat_kind", np.int64),
                  ("mat_comp_start", np.int64), ("img_first", np.int64), ("img_level", np.int64),
                  ("bvh_meta", np.int64), ("img_data", np.float32), ("obj_geom", np.float64),
                  ("tri_v", np.float64), ("comp", np.float64), ("bg_par", np.float64)):
        assert getattr(A, f).dtype == dt, f
    assert A.obj_geom.shape == (n, L.GEOM_WIDTH) and A.obj_motion.shape == (n, L.MOTION_WIDTH)
    assert A.mat_par.shape == (m, L.MAT_WIDTH) and A.mat_comp_start.shape == (m + 1,)
    assert set(A.obj_kind) <= {L.K_PLANE, L.K_RECT, L.K_DISC, L.K_CYLINDER, L.K_SPHERE, L.K_MESH}
    assert set(A.mat_kind) <= {L.M_UNIFORM, L.M_SINES, L.M_CHECKER, L.M_SQUARE, L.M_IMAGE}
    assert A.bg_kind in (L.BG_UNIFORM, L.BG_SKY, L.BG_PANORAMA)
    assert np.all((A.obj_mat >= 0) & (A.obj_mat < m))
    assert A.mat_comp_start[0] == 0 and A.mat_comp_start[-1] == A.comp.shape[0]
    assert np.all(np.diff(A.mat_comp_start) >= 0)
    assert np.all(np.diff(A.mat_comp_start)[A.mat_kind != L.M_SINES] == 0)
    for g in A.obj_geom:
        F = np.array([g[3:6], g[6:9], g[9:12]])
        assert np.allclose(F @ F.T, np.eye(3), atol=1e-12)  # orthonormal, either handedness
    n_img = A.img_first.shape[0] - 1
    assert np.all(np.diff(A.img_first) >= 1)
    for j in range(n_img):
        for off, h, w, _ in A.img_level[A.img_first[j]:A.img_first[j + 1]]:
            assert h >= 1 and w >= 1 and off + h * w <= A.img_data.shape[0]
    img_mats = A.mat_kind == L.M_IMAGE
    assert np.all((A.mat_par[img_mats, 0] >= 0) & (A.mat_par[img_mats, 0] < n_img))
    assert np.all(A.mat_par[img_mats, 1:3] > 0)
    if A.bg_kind == L.BG_PANORAMA:
        assert 0 <= A.bg_par[0] < n_img
    meshes = np.nonzero(A.obj_kind == L.K_MESH)[0]
    assert sum(A.obj_int[meshes, 1]) == A.tri_v.shape[0] and sum(A.obj_int[meshes, 3]) == A.bvh_box.shape[0]
    for i in meshes:
        t0, tc, b0, bc = A.obj_int[i]
        assert tc >= 1 and bc >= 1 and t0 + tc <= A.tri_v.shape[0] and b0 + bc <= A.bvh_box.shape[0]
        leaves = A.bvh_meta[b0:b0 + bc]
        leaves = leaves[leaves[:, 2] == 1]
        assert leaves[:, 1].sum() == tc  # every triangle in one leaf
    lo, hi = A.luminance_range
    assert lo <= hi and math.isfinite(lo) and math.isfinite(hi)


# ---------------------------------------------------------------------- presets
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_compiles_to_the_layout(presets, name):
    w = presets[name]
    A = w.compile()
    check_layout(A)
    assert w.compile() is A  # cached
    assert len(w.surface_names) == A.obj_kind.shape[0]
    P, R = w.random_poses(20, seed=1)
    assert P.shape == (20, 3) and R.shape == (20, 3, 3) and w.free_mask(P).all()
    assert name in w.summary() and "valid world" in w.summary()


def test_the_presets_hold_what_they_say(presets):
    A = presets["corridor"].compile()
    assert list(A.obj_kind) == [L.K_PLANE] * 3 and list(A.mat_kind) == [L.M_SINES] * 3
    assert np.isclose(2 * math.pi / A.comp[0, 0], 100.0) and np.isclose(2 * math.pi / A.comp[1, 1], 40.0)
    A = presets["arena"].compile()
    assert list(A.obj_kind) == [L.K_CYLINDER, L.K_DISC, L.K_DISC] and A.mat_kind[A.obj_mat[0]] == L.M_SQUARE
    assert np.isclose(A.mat_par[A.obj_mat[0], 0], 2 * math.pi * 150 / 12) and A.obj_geom[0, 13] == 300.0
    A = presets["wind-tunnel"].compile()
    assert list(A.obj_kind) == [L.K_RECT] * 6
    floor = int(np.argmin(A.obj_geom[:, 2]))
    assert A.mat_kind[A.obj_mat[floor]] == L.M_CHECKER and A.mat_par[A.obj_mat[floor], 0] == 60.0
    assert np.allclose(sorted(2 * A.obj_geom[:, 12]), [300, 300, 1500, 1500, 1500, 1500])  # u: y on the ends, x elsewhere
    A = presets["landing-post"].compile()
    assert A.bg_kind == L.BG_SKY and list(A.obj_kind) == [L.K_PLANE, L.K_CYLINDER, L.K_DISC]
    A = presets["meadow"].compile()
    assert A.bg_kind == L.BG_SKY and (A.obj_kind == L.K_SPHERE).sum() == 5 and A.img_first.shape[0] - 1 == 3
    A = presets["terrain-mesh"].compile()
    assert A.tri_v.shape == (10_000, 9) and A.mat_kind[A.obj_mat[0]] == L.M_IMAGE


def test_preset_parameters_and_names():
    spun = preset_world("arena", spin_deg_s=90.0).compile()
    assert np.isclose(spun.obj_motion[0, 3], 150.0 * math.radians(90.0) / 1000.0)  # du/dt = R omega, mm/ms
    assert np.all(spun.obj_motion[1:, 3] == 0.0)
    assert preset_world("meadow", seed=3).compile().obj_geom[1, 0] != preset_world("meadow").compile().obj_geom[1, 0]
    for bad, match in ((("hall",), "choose one of corridor, arena"), (("arena", {"colour": 1}), "no parameter 'colour'"),
                       (("arena", {"n_periods": 2.5}), "takes an integer"), (("arena", {"spin_deg_s": True}),
                                                                               "takes a finite number")):
        with pytest.raises(WorldError, match=match):
            preset_world(bad[0], **(bad[1] if len(bad) > 1 else {}))


@pytest.mark.parametrize("name", TOML_PRESETS)
def test_the_toml_presets_are_the_python_presets(presets, name):
    path = preset_file(name)
    assert path.read_text() == preset_toml(name)  # the shipped file is up to date
    bad = same_arrays(load_world(path).compile(), presets[name].compile())
    assert not bad, bad
    assert preset_file("terrain-mesh") is None


def test_the_corridor_preset_is_the_closed_loops_corridor(presets):
    from guf.experiments.config import VISION_CORRIDOR

    ref = world_from_scene(S.corridor(**VISION_CORRIDOR), free_space=presets["corridor"].spec.world.free_space
                           .model_dump(exclude_none=True, exclude={"boxes"}), name="corridor")
    assert not same_arrays(ref.compile(), presets["corridor"].compile())


# ---------------------------------------------------------------------- today's scenes
SCENES = {"corridor": S.corridor(), "arena": S.arena(), "floor": S.floor(), "walls": S.walls(),
          "noise-corridor": S.noise_corridor(), "corridor with ceiling": S.corridor(ceiling_height_mm=150.0),
          "arena with ceiling": S.arena(ceiling_height_mm=200.0, stripes="horizontal"),
          "square-wave walls": S.walls(texture=S.Texture(0.4, (S.Grating(30.0, 90.0, 0.5, 10.0),), square_harmonics=5))}


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_world_from_scene_keeps_the_scenes_textures_and_geometry(scene):
    sc = SCENES[scene]
    sa = sc.arrays()
    w = world_from_scene(sc)
    A = w.compile()
    check_layout(A)
    assert A.obj_kind.shape[0] == len(sc.surfaces) and A.bg_kind == L.BG_UNIFORM and A.bg_par[0] == sa.background
    for i, s in enumerate(sc.surfaces):
        g, m = A.obj_geom[i], A.obj_mat[i]
        assert A.mat_kind[m] == L.M_SINES and A.mat_mean[m] == sa.mean[i]
        rows = A.comp[A.mat_comp_start[m]:A.mat_comp_start[m + 1]]
        assert np.array_equal(rows, sa.comp[sa.comp_start[i]:sa.comp_start[i + 1]])
        if isinstance(s, S.Plane):
            assert A.obj_kind[i] == L.K_PLANE
            assert np.array_equal(g[3:6], s.normal) and np.array_equal(g[6:9], s.u_axis)
            assert np.array_equal(g[9:12], s.v_axis) and g[0:3] @ g[3:6] == s.offset_mm
            p = np.array([3.0, -7.0, 11.0])  # u, v of a point of the plane as the scene has them
            assert (p - g[0:3]) @ g[6:9] == p @ np.array(s.u_axis)
        else:
            assert A.obj_kind[i] == L.K_CYLINDER
            assert np.array_equal(g[0:3], [*s.centre_mm, 0.0]) and np.array_equal(g[3:12], [0, 0, 1, 1, 0, 0, 0, 1, 0])
            assert g[12] == s.radius_mm and g[13] == math.inf  # u = R azimuth from +x towards +y, v = z
    # the scene's free space: what its planes and cylinders bound
    P, _ = w.random_poses(200, seed=0)
    for p in P:
        sc.check_pose(p)


# ---------------------------------------------------------------------- bad worlds
def _obj_file(path, V, F, uv=None):
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    if uv is not None:
        lines += [f"vt {float(a)!r} {float(b)!r}" for a, b in uv]
        lines += ["f " + " ".join(f"{i + 1}/{i + 1}" for i in f) for f in F]
    else:
        lines += ["f " + " ".join(str(i + 1) for i in f) for f in F]
    path.write_text("\n".join(lines) + "\n")
    return path


TETRA_V = np.array([[0.0, 0.0, 0.0], [40.0, 0.0, 0.0], [0.0, 40.0, 0.0], [0.0, 0.0, 40.0]])
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])

BAD = {
    "unknown key": (HEAD.replace('name = "w"', 'name = "w"\ncolour = 3'), "world.colour: unknown key"),
    "unknown texture key": (HEAD + '[textures.a]\nkind = "checker"\nsize_mm = 10\nhue = 1\n', "textures.a.checker.hue: unknown key"),
    "unknown texture name": (HEAD + '[[objects]]\nkind = "ground"\ntexture = "grass"\n',
                             "objects.0.texture: unknown texture 'grass' (textures: none defined)"),
    "unknown kind": (HEAD + '[[objects]]\nkind = "cone"\n', "objects.0: an object needs kind = one of 'plane'"),
    "unknown texture kind": (HEAD + '[textures.a]\nkind = "marble"\n', "textures.a: a texture needs kind"),
    "no free space": ('[world]\nname = "w"\n', "world.free_space: Field required"),
    "nan": (HEAD + '[[objects]]\nkind = "sphere"\ncentre_mm = [0, 0, 50]\nradius_mm = nan\n',
            "objects.0.sphere.radius_mm: Input should be a finite number"),
    "zero box": (HEAD + '[[objects]]\nkind = "box"\ncentre_mm = [0, 0, 50]\nsize_mm = [0, 10, 10]\n',
                 "objects.0.box.size_mm.0: Input should be greater than 0"),
    "zero axis": (HEAD + '[[objects]]\nkind = "cylinder"\nbase_mm = [0, 0, 0]\naxis = [0, 0, 0]\nradius_mm = 5\n'
                  'height_mm = 10\n', "objects.0.cylinder.axis: axis must not be the zero vector"),
    "checker size": (HEAD + '[textures.a]\nkind = "checker"\n', "a checker needs size_mm"),
    "free box order": (HEAD.replace("max_mm = [100, 100, 100]", "max_mm = [100, -200, 100]"),
                       "max_mm must exceed min_mm"),
    "duplicate name": (HEAD + '[[objects]]\nkind = "ground"\nname = "g"\n[[objects]]\nkind = "ground"\nname = "g"\n'
                       'height_mm = -5\n', "name 'g' is already that of objects.0"),
    "rect solid": (HEAD + '[[objects]]\nkind = "rect"\ncentre_mm = [0, 0, 0]\nsize_mm = [1, 1]\nsolid = "inside"\n',
                   "solid = 'inside' is not for a rect"),
    "spinning pattern disc": (HEAD + '[[objects]]\nkind = "disc"\ncentre_mm = [0, 0, 0]\nradius_mm = 50\n'
                              'texture = { kind = "checker", size_mm = 10 }\nmotion = { spin_deg_s = 10 }\n',
                              "a spinning disc or cap needs a uniform texture"),
    "spinning box": (HEAD + '[[objects]]\nkind = "box"\ncentre_mm = [0, 0, 50]\nsize_mm = [1, 1, 1]\n'
                     'motion = { spin_deg_s = 10 }\n', "spin_deg_s is for cylinders, spheres and discs"),
    "caps unbounded": (HEAD + '[[objects]]\nkind = "cylinder"\nbase_mm = [0, 0, 0]\nradius_mm = 5\nheight_mm = inf\n'
                       'caps = true\n', "caps need a finite height_mm"),
    "no room": (HEAD + '[[objects]]\nkind = "box"\nname = "block"\ncentre_mm = [0, 0, 50]\nsize_mm = [400, 400, 400]\n',
                "has no room"),
    "no room clearance": (HEAD.replace("max_mm = [100, 100, 100]", "max_mm = [100, 100, 5]") +
                          '[[objects]]\nkind = "ground"\n', "has no room"),
    "missing mesh": (HEAD + '[[objects]]\nkind = "mesh"\nfile = "rock.obj"\n', "no mesh file"),
    "missing image": (HEAD + '[textures.a]\nkind = "image"\nfile = "bark.png"\nsize_u_mm = 10\nsize_v_mm = 10\n',
                      "textures.a.file: no image file"),
    "missing panorama": (HEAD.replace("[world.free_space]", '[world.background]\nkind = "panorama"\nfile = "sky.png"'
                                      '\n[world.free_space]'), "world.background.file: no image file"),
    "image and array": (HEAD + '[textures.a]\nkind = "image"\nsize_u_mm = 10\nsize_v_mm = 10\n',
                        "needs a file or an array"),
    "not toml": ("[world\n", "not valid TOML"),
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_worlds_are_one_line(tmp_path, kind):
    text, match = BAD[kind]
    with pytest.raises(WorldError) as e:
        loads_world(textwrap.dedent(text), source="w.toml", base_dir=tmp_path)
    msg = str(e.value)
    assert match in msg and "\n" not in msg and msg.startswith("w.toml: ") and len(msg) < 400, msg


BROKEN_MESH = {
    "garbage": (b"this is not a mesh\n", "has no faces"),
    "binary garbage stl": (b"\x00\x01\x02" * 7, ""),
    "nan vertex": (b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "is not finite"),
    "degenerate": (b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 3 2\n", "every one of its 2 triangles is degenerate"),
    "bad index": (b"v 0 0 0\nv 1 0 0\nf 1 2 3\n", ""),
}


@pytest.mark.parametrize("kind", sorted(BROKEN_MESH))
def test_broken_meshes_are_one_line_naming_the_file(tmp_path, kind):
    data, match = BROKEN_MESH[kind]
    ext = "stl" if "stl" in kind else "obj"
    (tmp_path / f"m.{ext}").write_bytes(data)
    with pytest.raises(MeshError) as e:
        loads_world(HEAD + f'[[objects]]\nkind = "mesh"\nname = "rock"\nfile = "m.{ext}"\n', "w.toml", tmp_path)
    msg = str(e.value)
    assert f"m.{ext}" in msg and "mesh 'rock'" in msg and match in msg and "\n" not in msg, msg


def test_bad_arrays_from_python():
    data = {"world": {"name": "w", "free_space": {"min_mm": [-1, -1, 0], "max_mm": [1, 1, 1]}},
            "objects": [{"kind": "mesh", "vertices_mm": np.zeros((3, 2)), "faces": [[0, 1, 2]]}]}
    with pytest.raises(WorldError, match=r"objects.0.mesh.vertices_mm: vertices_mm must be a non-empty array of "
                       r"shape \(N, 3\)"):
        world_from_data(data)
    data["objects"][0]["vertices_mm"] = np.eye(3)
    data["objects"][0]["faces"] = [[0.5, 1, 2]]
    with pytest.raises(WorldError, match="faces must be integer vertex indices"):
        world_from_data(data)
    data["world"]["free_space"] = {"min_mm": [-100, -100, 0], "max_mm": [100, 100, 100]}
    data["objects"][0].update(vertices_mm=TETRA_V, faces=TETRA_F[:3], solid="inside")
    with pytest.raises(MeshError, match=r"objects.0 \(mesh\): solid = 'inside' needs a closed \(watertight\) mesh"):
        world_from_data(data)
    data["objects"][0]["solid"] = "auto"  # an open mesh is not solid: its inside is free space
    world_from_data(data).check_pose((5.0, 5.0, 30.0), clearance_mm=1.0)


# ---------------------------------------------------------------------- poses
POSE_WORLD = HEAD + """
[[objects]]
kind = "ground"
name = "floor"

[[objects]]
kind = "box"
name = "post"
centre_mm = [50, 0, 30]
size_mm = [20, 20, 60]
rotate_deg = [0, 0, 30]

[[objects]]
kind = "sphere"
name = "ball"
centre_mm = [-50, 0, 50]
radius_mm = 15

[[objects]]
kind = "mesh"
name = "tetra"
file = "tetra.obj"
translate_mm = [0, 50, 20]
"""


@pytest.fixture()
def pose_world(tmp_path):
    _obj_file(tmp_path / "tetra.obj", TETRA_V, TETRA_F)
    return loads_world(POSE_WORLD, source="w.toml", base_dir=tmp_path)


@pytest.mark.parametrize("p, match", [
    ((50, 0, 30), "eye at (50, 0, 30) mm is inside box 'post' of world 'w'"),
    ((50 + 12 * math.cos(math.radians(30)), 12 * math.sin(math.radians(30)), 30), "within 2 mm of 'post'"),
    ((-50, 0, 50), "inside sphere 'ball'"),
    ((5, 55, 25), "inside mesh 'tetra'"),
    ((0, 0, -1), "below ground 'floor'"),
    ((0, 0, 3.2), "within 3.2 mm of 'floor' (clearance 10 mm)"),
    ((0, 0, 150), "outside the free space of world 'w' ([-100, 100] x [-100, 100] x [0, 100] mm)"),
    ((0, math.nan, 50), "3 finite numbers"),
])
def test_check_pose_names_the_problem(pose_world, p, match):
    with pytest.raises(PoseError) as e:
        pose_world.check_pose(p)
    assert match in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_free_poses_pass(pose_world):
    pose_world.check_pose((0.0, -50.0, 50.0))
    pose_world.check_pose((5.0, 55.0, 75.0))  # above the tetrahedron: outside it
    pose_world.check_pose((0.0, 0.0, 3.2), clearance_mm=3.0)
    d, who = pose_world.surface_distance([[0.0, 0.0, 7.0], [5.0, 55.0, 80.0]])
    assert np.allclose(d, [7.0, math.sqrt(5 ** 2 + 5 ** 2 + 20 ** 2)]) and list(who) == [0, 3]  # the apex


def test_random_poses_are_reproducible_free_and_within_tilt(pose_world):
    P, R = pose_world.random_poses(300, seed=7)
    P2, R2 = pose_world.random_poses(300, seed=7)
    assert np.array_equal(P, P2) and np.array_equal(R, R2)
    assert not np.array_equal(P, pose_world.random_poses(300, seed=8)[0])
    assert pose_world.free_mask(P).all()
    for p in P[:50]:
        pose_world.check_pose(p)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-12) and np.allclose(np.linalg.det(R), 1.0)
    pitch = np.degrees(-np.arcsin(R[:, 2, 0]))
    roll = np.degrees(np.arctan2(R[:, 2, 1], R[:, 2, 2]))
    yaw = np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    assert np.abs(pitch).max() <= 60.0 and np.abs(roll).max() <= 60.0 and np.abs(pitch).max() > 50.0
    assert yaw.min() < -150.0 and yaw.max() > 150.0
    from guf.vision.eye import attitude_from_angles

    assert np.allclose(R[0], attitude_from_angles(math.radians(yaw[0]), math.radians(pitch[0]), math.radians(roll[0])))
    _, Rs = pose_world.random_poses(100, seed=1, max_tilt_deg=10.0)
    assert np.degrees(np.arccos(np.clip(Rs[:, 2, 2], -1, 1))).max() < 15.0  # body z within ~sqrt(2) x 10 deg
    # uniform in the free space: the mean height of free points sits mid-way (solids are small)
    assert 40.0 < P[:, 2].mean() < 65.0


def test_terrain_below_is_solid(presets):
    w = presets["terrain-mesh"]
    assert np.abs(w.compile().tri_v[:, 2::3]).max() <= 40.0  # relief +-40 mm
    with pytest.raises(PoseError, match="below mesh 'terrain'"):
        w.check_pose((0.0, 0.0, -45.0))
    P, _ = w.random_poses(50, seed=2)
    assert w.free_mask(P).all()


# ---------------------------------------------------------------------- meshes
def test_obj_ply_and_stl_load_to_the_same_triangles(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.box(extents=(20.0, 30.0, 40.0))  # vertices exact in float32 (STL)
    texts = []
    for ext in ("obj", "ply", "stl"):
        m.export(tmp_path / f"b.{ext}")
        texts.append(HEAD + f'[[objects]]\nkind = "mesh"\nname = "crate"\nfile = "b.{ext}"\ntranslate_mm = [0, 0, 50]\n'
                     f'rotate_deg = [0, 0, 45]\nuv = "project"\n')
    worlds = [loads_world(t, f"{i}.toml", tmp_path) for i, t in enumerate(texts)]
    A = [w.compile() for w in worlds]
    for B in A[1:]:
        assert np.array_equal(B.tri_v, A[0].tri_v) and np.array_equal(B.tri_uv, A[0].tri_uv)
        assert np.array_equal(B.bvh_box, A[0].bvh_box) and np.array_equal(B.bvh_meta, A[0].bvh_meta)
    from guf.conventions import rot_z

    want = (m.vertices[m.faces] @ rot_z(math.radians(45.0)).T + [0, 0, 50]).reshape(-1, 9)

    def rows(a):
        return sorted(map(tuple, np.round(a, 9) + 0.0))

    assert rows(A[0].tri_v) == rows(want)
    assert A[0].tri_v.shape == (12, 9) and list(A[0].obj_kind) == [L.K_MESH]
    for w in worlds:  # closed: its inside is solid, also from the STL's unshared vertices
        with pytest.raises(PoseError, match="inside mesh 'crate'"):
            w.check_pose((0.0, 0.0, 50.0))


def test_mesh_containment_and_distance_match_the_shape():
    """Ray parity in a closed icosphere mesh is the sphere's inside, also for points on its vertices' verticals
    (rays through shared edges and vertices), and the brute-force distance is the sphere's (to the facets)."""
    from guf.vision.eye import icosphere

    V, F = icosphere(2)
    V = 50.0 * V
    w = world_from_data({"world": {"name": "ball", "free_space": {"min_mm": [-80, -80, -80], "max_mm": [80, 80, 80],
                                                                  "clearance_mm": 0.0}},
                         "objects": [{"kind": "mesh", "name": "ball", "vertices_mm": V, "faces": F}]})
    rng = np.random.default_rng(0)
    P = np.vstack([rng.uniform(-70, 70, (3000, 3)), V * rng.uniform(0.2, 1.3, (V.shape[0], 1))])
    r = np.linalg.norm(P, axis=1)
    clear = (r < 49.0) | (r > 50.0)  # the facets lie between 49.11 mm (icosphere(2)) and R = 50 mm from the centre
    solid, who = w.solid_mask(P)
    assert np.array_equal(solid[clear], r[clear] < 50.0) and set(who[solid]) == {0}
    d, _ = w.surface_distance(P[:400])
    assert np.all(np.abs(d - np.abs(r[:400] - 50.0)) <= 50.0 - 49.11)


def test_triangle_distance_is_the_nearest_point():
    from guf.vision.world.spec import triangle_distance

    rng = np.random.default_rng(1)
    A, B, C = (rng.normal(size=(200, 3)) for _ in range(3))
    P = 2 * rng.normal(size=(200, 3))
    d = triangle_distance(P, A, B, C)
    g = np.linspace(0, 1, 121)
    b1, b2 = [x.ravel() for x in np.meshgrid(g, g)]
    keep = b1 + b2 <= 1
    b1, b2 = b1[keep], b2[keep]
    for k in range(200):
        Q = A[k] + np.outer(b1, B[k] - A[k]) + np.outer(b2, C[k] - A[k])
        brute = np.linalg.norm(Q - P[k], axis=1).min()
        assert d[k] <= brute + 1e-12 and brute - d[k] < 0.05


def test_mesh_texture_coordinates(tmp_path):
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    _obj_file(tmp_path / "t.obj", TETRA_V, TETRA_F, uv)
    base = HEAD + '[[objects]]\nkind = "mesh"\nfile = "t.obj"\ntranslate_mm = [0, 0, 10]\n'
    A = loads_world(base + 'uv = "file"\nuv_unit_mm = [100, 200]\n', "w", tmp_path).compile()
    tri_v, tri_uv = A.tri_v.reshape(-1, 3, 3), A.tri_uv.reshape(-1, 3, 2)
    for tv, tu in zip(tri_v, tri_uv):
        for p, q in zip(tv, tu):
            k = int(np.argmin(np.linalg.norm(TETRA_V + [0, 0, 10] - p, axis=1)))
            assert np.allclose(q, uv[k] * [100, 200])
    A = loads_world(base + 'uv = "project"\nproject_axis = "y"\n', "w", tmp_path).compile()
    assert np.array_equal(A.tri_uv.reshape(-1, 3, 2), A.tri_v.reshape(-1, 3, 3)[:, :, [0, 2]])
    with pytest.raises(MeshError, match="has no texture coordinates"):
        _obj_file(tmp_path / "n.obj", TETRA_V, TETRA_F)
        loads_world(base.replace("t.obj", "n.obj") + 'uv = "file"\n', "w", tmp_path)


def test_a_mesh_from_arrays_is_the_mesh_from_its_file(tmp_path):
    _obj_file(tmp_path / "t.obj", TETRA_V, TETRA_F)
    f = loads_world(HEAD + '[[objects]]\nkind = "mesh"\nfile = "t.obj"\nscale = 0.5\n', "w", tmp_path).compile()
    data = {"world": {"name": "w", "free_space": {"min_mm": [-100, -100, 0], "max_mm": [100, 100, 100]}},
            "objects": [{"kind": "mesh", "vertices_mm": TETRA_V, "faces": TETRA_F, "scale": 0.5}]}
    assert not same_arrays(world_from_data(data).compile(), f)


# ---------------------------------------------------------------------- geometry and motion
def test_primitives_compile_to_their_frames():
    w = loads_world(HEAD + """
[[objects]]
kind = "box"
centre_mm = [0, 0, 50]
size_mm = [10, 20, 30]
faces = { top = { kind = "checker", size_mm = 4 } }
motion = { velocity_mm_s = [100, 0, 0], texture_velocity_mm_s = [0, 20] }

[[objects]]
kind = "cylinder"
base_mm = [50, 50, 10]
axis = [1, 0, 0]
radius_mm = 5
height_mm = 20
caps = "bottom"
motion = { spin_deg_s = 180 }

[[objects]]
kind = "disc"
centre_mm = [-50, -50, 10]
radius_mm = 7
normal = [0, 1, 0]
""", "w")
    A = w.compile()
    check_layout(A)
    assert list(A.obj_kind) == [L.K_RECT] * 6 + [L.K_CYLINDER, L.K_DISC, L.K_DISC]
    top = 4
    assert np.array_equal(A.obj_geom[top, 0:6], [0, 0, 65, 0, 0, 1]) and np.array_equal(A.obj_geom[top, 12:14], [5, 10])
    assert A.mat_kind[A.obj_mat[top]] == L.M_CHECKER and A.mat_kind[A.obj_mat[0]] == L.M_UNIFORM
    assert np.allclose(A.obj_motion[:6, 0:5], [0.1, 0, 0, 0, 0.02])
    assert np.array_equal(A.obj_geom[6, 3:6], [1, 0, 0]) and A.obj_geom[6, 13] == 20.0
    assert np.isclose(A.obj_motion[6, 3], 5 * math.pi / 1000) and A.obj_motion[7, 3] == 0.0
    assert np.array_equal(A.obj_geom[7, 0:3], [50, 50, 10])  # the bottom cap at the base
    assert w.surface_names == ["objects.0"] * 6 + ["objects.1"] * 2 + ["objects.2"]


def test_luminance_range_spans_surfaces_and_background():
    w = loads_world(HEAD.replace("[world.free_space]", '[world.background]\nkind = "sky"\nhorizon_luminance = 0.6\n'
                                 'zenith_luminance = 1.2\nbelow_luminance = 0.3\n[world.free_space]') + """
[[objects]]
kind = "ground"
texture = { kind = "checker", size_mm = 10, contrast = 0.5, mean_luminance = 0.2 }
""", "w")
    assert w.luminance_range == (0.1, 1.2) and w.compile().luminance_range == (0.1, 1.2)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # imageio trying its plugins on the bad file
def test_image_noise_and_panorama_textures(tmp_path):
    import imageio.v3 as iio

    from guf.vision.world.textures import load_image, noise_image

    img = (np.arange(32 * 64).reshape(32, 64) * 7 % 256).astype(np.uint8)
    iio.imwrite(tmp_path / "bark.png", img)
    iio.imwrite(tmp_path / "sky.png", img[:, ::-1].copy())
    text = HEAD.replace("[world.free_space]", '[world.background]\nkind = "panorama"\nfile = "sky.png"\ngain = 0.5\n'
                        'offset = 0.2\nyaw_deg = 90\n[world.free_space]') + """
[textures.bark]
kind = "image"
file = "bark.png"
size_u_mm = 100
size_v_mm = 50
gain = 0.8
offset = 0.1
phase_u_deg = 90

[[objects]]
kind = "ground"
texture = "bark"

[[objects]]
kind = "sphere"
centre_mm = [0, 0, 50]
radius_mm = 10
texture = { kind = "noise", seed = 4, period_mm = 40, size_px = 64, mean_luminance = 0.4 }
"""
    w = loads_world(text, "w.toml", tmp_path)
    A = w.compile()
    check_layout(A)
    assert A.img_first.shape[0] - 1 == 3 and A.bg_kind == L.BG_PANORAMA
    bark, noise, sky = load_image(tmp_path / "bark.png"), noise_image(4, size_px=64, mean=0.4), load_image(tmp_path / "sky.png")
    m0, m1 = A.obj_mat[0], A.obj_mat[1]
    ib, inz = int(A.mat_par[m0, 0]), int(A.mat_par[m1, 0])
    assert np.array_equal(A.mat_par[m0, 1:7], [100, 50, 0.8, 0.1, 0.25, 0.0]) and A.mat_kind[m1] == L.M_IMAGE
    assert np.array_equal(A.mat_par[m1, 1:5], [40, 40, 1.0, 0.0]) and np.isclose(A.mat_mean[m1], 0.4)
    assert np.isclose(A.mat_mean[m0], 0.1 + 0.8 * bark.mean())
    for j, im in ((ib, bark), (inz, noise), (int(A.bg_par[0]), sky)):
        off, h, wd, _ = A.img_level[A.img_first[j]]
        assert np.array_equal(A.img_data[off:off + h * wd].reshape(h, wd), im.astype(np.float32))
    assert np.allclose(A.bg_par[1:4], [math.pi / 2, 0.5, 0.2])
    lo = min(0.1 + 0.8 * bark.min(), noise.min(), 0.2 + 0.5 * sky.min())
    hi = max(0.1 + 0.8 * bark.max(), noise.max(), 0.2 + 0.5 * sky.max())
    assert np.allclose(w.luminance_range, (lo, hi))
    # an image as an array (Python API) is that array
    arr = np.linspace(0, 1, 12).reshape(3, 4)
    wa = world_from_data({"world": {"name": "a", "free_space": {"min_mm": [-1, -1, 20], "max_mm": [1, 1, 30]}},
                          "objects": [{"kind": "ground", "texture": {"kind": "image", "array": arr, "size_u_mm": 10,
                                                                     "size_v_mm": 10}}]}).compile()
    assert np.array_equal(wa.img_data[:12].reshape(3, 4), arr.astype(np.float32))
    # an unreadable image: one line naming the file
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(WorldError) as e:
        loads_world(text.replace('file = "bark.png"', 'file = "bad.png"'), "w.toml", tmp_path)
    assert "textures.bark.file" in str(e.value) and "bad.png" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(WorldError, match="noise mean must lie in"):
        loads_world(text.replace("mean_luminance = 0.4", "mean_luminance = 1.5"), "w.toml", tmp_path)


# ---------------------------------------------------------------------- guf config check
def test_config_check_on_a_world_file(tmp_path):
    from guf.cli import app

    path = preset_file("landing-post")
    res = CliRunner().invoke(app, ["config", "check", str(path)])
    assert res.exit_code == 0, res.output
    line = res.output.strip()
    assert line.startswith(f"# {path}: valid world 'landing-post': 2 objects (3 surfaces), 0 triangles, 0 images, "
                           "luminance range 0.075..1, free space [-300, 300] x [-300, 300] x [0, 300] mm"), line
    assert len(res.output.strip().splitlines()) == 1


@pytest.mark.parametrize("kind", ["unknown texture name", "missing mesh", "no room"])
def test_config_check_refuses_a_bad_world_in_one_line(tmp_path, capsys, kind):
    from guf.cli import main

    text, match = BAD[kind]
    path = tmp_path / "w.toml"
    path.write_text(text)
    with pytest.raises(SystemExit) as e:
        main(["config", "check", str(path)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and match in err and str(path) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_config_is_still_checked_as_a_config(tmp_path):
    from guf.cli import app

    path = tmp_path / "c.toml"
    path.write_text('name = "x"\n')
    res = CliRunner().invoke(app, ["config", "check", str(path)])
    assert res.exit_code == 0 and ": valid; run key" in res.output


def test_world_errors_are_guf_errors():
    assert issubclass(WorldError, GufError) and issubclass(MeshError, WorldError) and issubclass(PoseError, GufError)


def test_noise_sines_texture_is_the_sines_texture_of_its_noise():
    """kind = "noise-sines" is a mean plus NoiseSines (its own fields): it renders exactly as a "sines" texture
    whose ``noise`` holds the same parameters, and refuses an inverted band the same way."""
    from guf.vision.eye import Eye
    from guf.vision.world.render import WorldRenderer

    noise = {"seed": 7, "contrast_rms": 0.25, "wavelength_min_mm": 6.0, "wavelength_max_mm": 40.0, "n_components": 32}

    def world(tex):
        return world_from_data({"world": {"name": "n", "free_space": {"min_mm": [-100, -100, 1],
                                                                      "max_mm": [100, 100, 100]}},
                                "objects": [{"kind": "ground", "name": "g", "texture": tex}]})

    eye = Eye.icosphere()
    pose = (np.array([3.0, -2.0, 30.0]), np.eye(3))
    a = WorldRenderer(eye, world({"kind": "noise-sines", "mean_luminance": 0.4, **noise})).render(*pose)
    b = WorldRenderer(eye, world({"kind": "sines", "mean_luminance": 0.4, "noise": noise})).render(*pose)
    assert np.array_equal(a, b) and a.std() > 0.01
    bad = {**noise, "wavelength_min_mm": 50.0}
    for tex in ({"kind": "noise-sines", **bad}, {"kind": "sines", "noise": bad}):
        with pytest.raises(WorldError, match="wavelength_min_mm must not exceed wavelength_max_mm"):
            world(tex)
