"""``guf eye ...``: render the fly's view (a thin layer over guf.vision)."""

from __future__ import annotations

import json
import math

import click

from guf.errors import GufError


class _FiniteFloat(click.ParamType):
    """A finite float (inf and nan are refused at the edge: the renderer would turn them into NaN poses)."""

    name = "float"

    def convert(self, value, param, ctx):
        """The value as a finite float, or click's one-line usage error."""
        try:
            v = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(v):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return v


FINITE = _FiniteFloat()


def load_eye_map(path, acceptance_deg):
    """The eye map at ``path``, or a GufError naming the file and the problem (any reader failure: too few,
    NaN, zero or coplanar rows, a file that is not text)."""
    from guf.vision.eye import Eye

    try:
        return Eye.from_csv(path, acceptance_deg)
    except GufError:
        raise
    except Exception as e:  # noqa: BLE001 - scipy's QhullError, numpy's ValueError, decoding: one line
        msg = " ".join(str(e).split())[:160]
        raise GufError(f"--eye-map {path}: not a usable eye map ({type(e).__name__}: {msg})") from e


def load_world_arg(name_or_path):
    """A world from ``--world``: a preset's name or a world file (guf.vision.world.presets.world_of); a
    GufError naming ``--world`` and the problem otherwise."""
    from guf.vision.world.presets import world_of
    from guf.vision.world.spec import WorldError

    try:
        return world_of(name_or_path)
    except WorldError as e:
        raise WorldError(f"--world: {e}") from None


@click.group()
def eye():
    """The compound eye: receptor renders of named scenes and worlds, and how well a world is rendered (units at
    this edge: mm, deg)."""


@eye.command()
@click.option("--scene", "scene_name", default="corridor", show_default=True,
              help="Scene name: corridor, floor, walls, arena, noise-corridor.")
@click.option("--world", "world_arg", default=None,
              help="A world instead of a scene: a preset (corridor, arena, wind-tunnel, landing-post, meadow, "
                   "terrain-mesh) or a world file (TOML); rendered by the ray-casting renderer at the full pose.")
@click.option("--roll-deg", type=FINITE, default=0.0, show_default=True,
              help="Eye roll (deg, + right side down); with --world (the head's attitude is the pose's).")
@click.option("--time-ms", type=FINITE, default=0.0, show_default=True, help="Time (ms) of a world's moving objects.")
@click.option("--x-mm", type=FINITE, default=0.0, show_default=True, help="Eye position x (mm, world, forward).")
@click.option("--y-mm", type=FINITE, default=0.0, show_default=True, help="Eye position y (mm, world, left).")
@click.option("--z-mm", type=FINITE, default=50.0, show_default=True, help="Eye position z (mm, world, up).")
@click.option("--yaw-deg", type=FINITE, default=0.0, show_default=True, help="Body yaw (deg, + turns left).")
@click.option("--pitch-deg", type=FINITE, default=0.0, show_default=True, help="Body pitch (deg, + nose down).")
@click.option("--head", type=click.Choice(["level", "follow"]), default="level", show_default=True,
              help="Head holds a level attitude, or follows the body.")
@click.option("--eye-map", type=click.Path(dir_okay=False), default=None,
              help="CSV of receptor unit vectors x,y,z (eye frame); default: the 642-facet icosphere.")
@click.option("--acceptance-deg", type=FINITE, default=7.53, show_default=True, help="Acceptance angle (FWHM, deg).")
@click.option("--width-mm", type=FINITE, default=None, help="Corridor/walls width (mm).")
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Output figure (png/pdf/svg).")
@click.option("--json", "as_json", is_flag=True, help="Print the receptor values as JSON.")
def render(scene_name, world_arg, roll_deg, time_ms, x_mm, y_mm, z_mm, yaw_deg, pitch_deg, head, eye_map,
           acceptance_deg, width_mm, out, as_json):
    """Render the paper's Fig. 4: the scene (or a world) from the fly's position and as seen through the
    receptors."""
    from guf.io import check_figure_path
    from guf.vision.eye import Eye, attitude_from_angles, eye_rotation
    from guf.vision.figures import fig4, world_fig4
    from guf.vision.scene import make_scene

    check_figure_path(out, what="--out")
    if world_arg is not None:
        if width_mm is not None:
            raise GufError("--width-mm applies to --scene, not to --world (a world file sets its own sizes)")
        w = load_world_arg(world_arg)
        p = (x_mm, y_mm, z_mm)
        w.check_pose(p, clearance_mm=0.0)
        e = load_eye_map(eye_map, acceptance_deg) if eye_map else Eye.icosphere(3, acceptance_deg)
        R_WE = attitude_from_angles(math.radians(yaw_deg), math.radians(pitch_deg), math.radians(roll_deg))
        v = world_fig4(e, w, p, R_WE, out, time_ms=time_ms,
                       title=f"{w.name} at ({x_mm:g}, {y_mm:g}, {z_mm:g}) mm, roll {roll_deg:g}, pitch "
                             f"{pitch_deg:g}, yaw {yaw_deg:g} deg")
        if as_json:
            click.echo(json.dumps({"world": w.name, "eye": e.name, "position_mm": list(p),
                                   "roll_pitch_yaw_deg": [roll_deg, pitch_deg, yaw_deg], "time_ms": time_ms,
                                   "values": v.tolist()}))
        else:
            from guf.progress import quiet

            if not quiet():
                click.echo(f"wrote {out}: {e.n_receptors} receptors, luminance {v.min():.3f}..{v.max():.3f}")
        return
    if roll_deg != 0.0:
        raise GufError("--roll-deg needs --world (a named scene renders the level or following head of a body "
                       "with yaw and pitch)")
    params = {}
    if width_mm is not None:
        if scene_name not in ("corridor", "walls", "noise-corridor"):
            raise GufError(f"--width-mm applies to corridor, walls and noise-corridor, not {scene_name!r}")
        params["width_mm"] = width_mm
    sc = make_scene(scene_name, **params)
    p = (x_mm, y_mm, z_mm)
    sc.check_pose(p)
    e = load_eye_map(eye_map, acceptance_deg) if eye_map else Eye.icosphere(3, acceptance_deg)
    R_WE = eye_rotation(attitude_from_angles(math.radians(yaw_deg), math.radians(pitch_deg)), head)
    v = fig4(e, sc, p, R_WE, out, title=f"{scene_name} at ({x_mm:g}, {y_mm:g}, {z_mm:g}) mm")
    if as_json:
        click.echo(json.dumps({"scene": scene_name, "eye": e.name, "position_mm": list(p), "values": v.tolist()}))
    else:
        from guf.progress import quiet  # guf --quiet (or GUF_QUIET=1) drops this informational line

        if not quiet():
            click.echo(f"wrote {out}: {e.n_receptors} receptors, luminance {v.min():.3f}..{v.max():.3f}")


@eye.command("check")
@click.option("--world", "world_arg", required=True,
              help="A preset (corridor, arena, wind-tunnel, landing-post, meadow, terrain-mesh) or a world file (TOML).")
@click.option("--poses", type=click.IntRange(1, 10000), default=20, show_default=True,
              help="Random poses: positions in the world's free space, heading uniform, roll and pitch within "
                   "+-max-tilt.")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True, help="Seed of the poses.")
@click.option("--max-tilt-deg", type=click.FloatRange(0.0, 90.0), default=60.0, show_default=True,
              help="Largest roll and pitch (deg).")
@click.option("--reference-rays", type=click.IntRange(256, 262144), default=16384, show_default=True,
              help="Rays per receptor of the converged reference (its convergence is reported).")
@click.option("--eye-map", type=click.Path(dir_okay=False), default=None,
              help="CSV of receptor unit vectors x,y,z (eye frame); default: the 642-facet icosphere.")
@click.option("--acceptance-deg", type=FINITE, default=7.53, show_default=True, help="Acceptance angle (FWHM, deg).")
@click.option("--json", "as_json", is_flag=True, help="Print the whole report as JSON.")
@click.option("--progress/--no-progress", default=True, show_default=True)
def check(world_arg, poses, seed, max_tilt_deg, reference_rays, eye_map, acceptance_deg, as_json, progress):
    """How well a world is rendered: random poses against a converged reference (receptor error max and 99th
    percentile, as a fraction of the world's luminance range) and the renderer's frames/s on one thread."""
    from guf.progress import bar, quiet
    from guf.vision.eye import Eye
    from guf.vision.world.check import eye_check, summary_line

    w = load_world_arg(world_arg)
    e = load_eye_map(eye_map, acceptance_deg) if eye_map else Eye.icosphere(3, acceptance_deg)
    with bar(total=poses, desc=f"eye check {w.name}", unit="pose", enabled=progress) as b:
        rep = eye_check(w, e, poses, seed, max_tilt_deg, reference_rays, progress=lambda _msg: b.update(1))
    if as_json:
        click.echo(json.dumps(rep))
    elif not quiet():
        click.echo(summary_line(rep))
