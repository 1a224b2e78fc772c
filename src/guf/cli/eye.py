"""``guf eye ...``: render the fly's view (a thin layer over guf.vision)."""

from __future__ import annotations

import json
import math

import click

from guf.errors import GufError


@click.group()
def eye():
    """The compound eye: receptor renders of named scenes (units at this edge: mm, deg)."""


@eye.command()
@click.option("--scene", "scene_name", default="corridor", show_default=True,
              help="Scene name: corridor, floor, walls, arena, noise-corridor.")
@click.option("--x-mm", type=float, default=0.0, show_default=True, help="Eye position x (mm, world, forward).")
@click.option("--y-mm", type=float, default=0.0, show_default=True, help="Eye position y (mm, world, left).")
@click.option("--z-mm", type=float, default=50.0, show_default=True, help="Eye position z (mm, world, up).")
@click.option("--yaw-deg", type=float, default=0.0, show_default=True, help="Body yaw (deg, + turns left).")
@click.option("--pitch-deg", type=float, default=0.0, show_default=True, help="Body pitch (deg, + nose down).")
@click.option("--head", type=click.Choice(["level", "follow"]), default="level", show_default=True,
              help="Head holds a level attitude, or follows the body.")
@click.option("--eye-map", type=click.Path(dir_okay=False), default=None,
              help="CSV of receptor unit vectors x,y,z (eye frame); default: the 642-facet icosphere.")
@click.option("--acceptance-deg", type=float, default=7.53, show_default=True, help="Acceptance angle (FWHM, deg).")
@click.option("--width-mm", type=float, default=None, help="Corridor/walls width (mm).")
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Output figure (png/pdf/svg).")
@click.option("--json", "as_json", is_flag=True, help="Print the receptor values as JSON.")
def render(scene_name, x_mm, y_mm, z_mm, yaw_deg, pitch_deg, head, eye_map, acceptance_deg, width_mm, out, as_json):
    """Render the paper's Fig. 4: the scene from the fly's position and as seen through the receptors."""
    from guf.vision.eye import Eye, attitude_from_angles, eye_rotation
    from guf.vision.figures import fig4
    from guf.vision.scene import make_scene

    params = {}
    if width_mm is not None:
        if scene_name not in ("corridor", "walls", "noise-corridor"):
            raise GufError(f"--width-mm applies to corridor, walls and noise-corridor, not {scene_name!r}")
        params["width_mm"] = width_mm
    sc = make_scene(scene_name, **params)
    p = (x_mm, y_mm, z_mm)
    sc.check_pose(p)
    e = Eye.from_csv(eye_map, acceptance_deg) if eye_map else Eye.icosphere(3, acceptance_deg)
    R_WE = eye_rotation(attitude_from_angles(math.radians(yaw_deg), math.radians(pitch_deg)), head)
    v = fig4(e, sc, p, R_WE, out, title=f"{scene_name} at ({x_mm:g}, {y_mm:g}, {z_mm:g}) mm")
    if as_json:
        click.echo(json.dumps({"scene": scene_name, "eye": e.name, "position_mm": list(p), "values": v.tolist()}))
    else:
        click.echo(f"wrote {out}: {e.n_receptors} receptors, luminance {v.min():.3f}..{v.max():.3f}")
