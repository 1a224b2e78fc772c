"""The ``guf`` command line: a thin layer over the library (every command is a library call).

Built on click. Errors on bad input exit non-zero (2) with a one-line reason on stderr. ``guf`` alone (or a
command group alone: ``guf config``) prints its help and exits 0; ``python -m guf`` is the same command.
The global ``--quiet`` / ``-q`` (or ``GUF_QUIET=1``) silences progress bars and the informational lines
(what was written where), never errors, warnings or the output asked for (JSON, tables, TOML).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Optional

import click

from guf._version import __version__
from guf.errors import GufError

COEF_SETS = click.Choice(["fmech", "dickinson1999"])


class _EndOfInput(Exception):
    """An EOFError raised by a command (a file or stream that ended early), kept apart from click's Abort
    (click turns EOFError into Abort, which guf reports as an interruption)."""


class _App(click.Group):
    """The top-level group: a command's EOFError reaches the edge as _EndOfInput, not as click's Abort."""

    def invoke(self, ctx):
        """Invoke the group and its command, an EOFError re-raised as _EndOfInput (chained)."""
        try:
            return super().invoke(ctx)
        except EOFError as e:
            raise _EndOfInput(str(e) or "unexpected end of input") from e


#: the edge's switches for this invocation (set by the top-level group's options)
_EDGE = {"debug": False, "quiet": False}


def _set_quiet(quiet: bool) -> None:
    """Switch --quiet on or off for this invocation: guf.progress's setting (every library progress bar
    reads it) and $GUF_QUIET for worker processes started meanwhile (the old value comes back with False)."""
    import os

    from guf import progress

    if quiet:
        _EDGE.setdefault("env", os.environ.get(progress.ENV))
        os.environ[progress.ENV] = "1"
    elif "env" in _EDGE:
        old = _EDGE.pop("env")
        if old is None:
            os.environ.pop(progress.ENV, None)
        else:
            os.environ[progress.ENV] = old
    _EDGE["quiet"] = quiet
    progress.set_quiet(True if quiet else None)


def quiet() -> bool:
    """True when informational output is silenced (--quiet, or GUF_QUIET=1): guf.progress's switch, which
    --quiet sets (guf.cli.eye reads it there)."""
    from guf import progress

    return progress.quiet()


def info(message: str, err: bool = False) -> None:
    """Print an informational line (what was written where, a summary beside the files), unless --quiet."""
    if not quiet():
        click.echo(message, err=err)


@click.group(cls=_App, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, "--version", prog_name="guf", message="%(prog)s %(version)s")
@click.option("--debug", is_flag=True, help="Show the traceback of an error instead of its one-line message.")
@click.option("-q", "--quiet", "quiet_", is_flag=True,
              help="No progress bars and no informational lines (what was written where); errors, warnings and "
                   "the output asked for (JSON, tables, TOML) still print. GUF_QUIET=1 does the same.")
def app(debug, quiet_):
    """guf: closed-loop fruit-fly flight on a re-implementation of the Grand Unified Fly
    (Epstein et al., ACC 2007). Units at this edge: Hz, degrees, m/s, ms, mm.

    `guf COMMAND --help` describes a command; `python -m guf` is the same program."""
    _EDGE["debug"] = debug
    _set_quiet(quiet_)


def _check_out(path, what="--out"):
    """Check an output folder before any work (guf.io.check_output_folder); the path."""
    from guf.io import check_output_folder

    return check_output_folder(path, what=what)


def _check_plot(path, what="--plot"):
    """Check a figure path before any work (guf.io.check_figure_path); the path (None stays None)."""
    if path is None:
        return None
    from guf.io import check_figure_path

    return check_figure_path(path, what=what)


def _parse_formats(ctx, param, value):
    """--format's value as a tuple of figure formats (guf.io.figure_format_list over guf.io.FIGURE_FORMATS)."""
    from guf.io import FIGURE_FORMATS, figure_format_list

    try:
        return figure_format_list(value, allowed=FIGURE_FORMATS)
    except GufError as e:
        raise click.BadParameter(str(e), ctx=ctx, param=param) from None


def _format_option(f):
    """The --format option of the commands that write figures into a folder."""
    return click.option("--format", "formats", default="png", show_default=True, callback=_parse_formats,
                        metavar="FMT[,FMT...]",
                        help="Figure file formats, comma-separated, from png, pdf, svg (e.g. png,pdf,svg: "
                             "each figure in each format).")(f)


@app.group()
def report():
    """Reports that write data and figures to a folder."""


def _model(coefficients: str, strips: int, rotational: float = 0.75, added_mass: bool = False):
    from guf.plant.aero import Aero
    from guf.plant.model import FlyModel

    return FlyModel(aero=Aero(n_strips=strips, coefficients=coefficients, rotational=rotational,
                              added_mass=added_mass))


@app.command()
@click.option("--frequency-hz", type=float, default=220.0, show_default=True, help="Wingbeat frequency f (Hz).")
@click.option("--mean-stroke-deg", type=float, default=0.0, show_default=True,
              help="Mean stroke angle offset (deg, positive = backwards).")
@click.option("--speed-m-s", type=float, default=0.0, show_default=True, help="Forward body speed, world frame (m/s).")
@click.option("--vertical-speed-m-s", type=float, default=0.0, show_default=True, help="Vertical body speed, up positive (m/s).")
@click.option("--pitch-deg", type=float, default=0.0, show_default=True, help="Body pitch (deg, positive nose down).")
@click.option("--coefficients", type=COEF_SETS, default="fmech", show_default=True, help="Force-coefficient set of the wings.")
@click.option("--strips", type=click.IntRange(1, 1000), default=20, show_default=True, help="Blade elements per wing.")
@click.option("--phases", type=click.IntRange(8, 100000), default=200, show_default=True,
              help="Wing phases averaged over one wingbeat.")
@click.option("--added-mass/--no-added-mass", default=False, show_default=True, help="Include the added-mass force.")
@click.option("--hover", is_flag=True, help="Solve for the hover trim of the full model instead.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def forces(frequency_hz, mean_stroke_deg, speed_m_s, vertical_speed_m_s, pitch_deg, coefficients, strips, phases,
           added_mass, hover, as_json):
    """Wingbeat-averaged force and moment on the fly (left wing, right wing, body), or the hover trim."""
    from guf.plant.forces import cached_hover_trim, force_report
    from guf.plant.kinematics import WingCommand

    model = _model(coefficients, strips, added_mass=added_mass)
    if hover:
        trim = cached_hover_trim(model, n_phase=phases)
        d = trim.to_dict()
        out = {"guf_version": __version__, "coefficients": coefficients, "hover_trim": d,
               "weight": model.weight, "units": {"weight": "mN", "force": "mN", "moment": "uN*m",
                                                 "frequency": "Hz", "angles": "deg"}}
        if trim.found:
            out["forces"] = force_report(model, trim.command, pitch_deg=d["pitch_deg"], n_phase=phases)
        if as_json:
            click.echo(json.dumps(out, indent=2))
        else:
            click.echo(d["message"])
            click.echo(f"  frequency   {d['frequency_hz']:.3f} Hz\n  mean stroke {d['mean_stroke_deg']:.3f} deg\n"
                       f"  pitch       {d['pitch_deg']:.3f} deg\n  |net force| {d['force_residual_norm_over_weight']:.2e} W")
        if not trim.found:
            sys.exit(1)
        return
    cmd = WingCommand.from_edge(frequency_hz=frequency_hz, mean_stroke_deg=mean_stroke_deg)
    rep = force_report(model, cmd, speed_m_s=speed_m_s, vertical_speed_m_s=vertical_speed_m_s, pitch_deg=pitch_deg,
                       n_phase=phases)
    if as_json:
        click.echo(json.dumps(rep, indent=2))
        return
    click.echo(f"weight {rep['weight']:.6f} mN; mean vertical force / weight {rep['vertical_force_over_weight']:.4f}")
    click.echo(f"{'part':<18}{'Fx_W':>11}{'Fy_W':>11}{'Fz_W':>11}{'My_B':>11}   (mN, uN*m)")
    for part, d in rep["parts"].items():
        F, M = d["force_world_frame"], d["moment_body_frame"]
        click.echo(f"{part:<18}{F[0]:>11.5f}{F[1]:>11.5f}{F[2]:>11.5f}{M[1]:>11.6f}")


@app.command("fly")
@click.option("--duration-ms", type=float, default=200.0, show_default=True, help="Simulated time (ms).")
@click.option("--frequency-hz", type=float, default=220.0, show_default=True, help="Wingbeat frequency f (Hz).")
@click.option("--mean-stroke-deg", type=float, default=0.0, show_default=True,
              help="Mean stroke angle offset (deg, positive = backwards).")
@click.option("--pitch-deg", type=float, default=0.0, show_default=True, help="Initial pitch (deg, positive nose down).")
@click.option("--speed-m-s", type=float, default=0.0, show_default=True, help="Initial forward speed (m/s).")
@click.option("--hover", is_flag=True,
              help="Start from the hover trim (its frequency, mean stroke and pitch; steady flapping, no ramp).")
@click.option("--longitudinal", is_flag=True, help="Hold the fly in the x-z plane (as the paper).")
@click.option("--steps-per-beat", type=click.IntRange(4, 100000), default=40, show_default=True,
              help="Integration steps per wingbeat.")
@click.option("--method", type=click.Choice(["rk4", "rk2", "euler"]), default="rk4", show_default=True)
@click.option("--ramp/--no-ramp", default=True, show_default=True, help="fmech's start-up ramp of the wing motion.")
@click.option("--coefficients", type=COEF_SETS, default="fmech", show_default=True)
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output folder.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar on long runs.")
@click.option("--plot/--no-plot", default=True, show_default=True,
              help="Draw DIR/trajectory.png (--no-plot: write the netCDF only, without importing matplotlib).")
@_format_option
def fly_cmd(duration_ms, frequency_hz, mean_stroke_deg, pitch_deg, speed_m_s, hover, longitudinal, steps_per_beat,
            method, ramp, coefficients, out, progress, plot, formats):
    """Open-loop flight under a held wing command: DIR/trajectory.nc and DIR/trajectory.png."""
    import math

    from guf.errors import EnvelopeError
    from guf.plots import DrawingProcess  # matplotlib itself only where it draws

    if not (math.isfinite(duration_ms) and 0 < duration_ms <= 600000):
        raise EnvelopeError(f"duration_ms={duration_ms:g} must be in (0, 600000]")
    _check_out(out)
    drawer = DrawingProcess().start() if plot else None  # imports matplotlib while the fly flies
    try:
        _fly(drawer, model_args=(coefficients,), hover=hover, frequency_hz=frequency_hz,
             mean_stroke_deg=mean_stroke_deg, pitch_deg=pitch_deg, speed_m_s=speed_m_s, ramp=ramp,
             longitudinal=longitudinal, steps_per_beat=steps_per_beat, method=method, duration_ms=duration_ms,
             out=out, progress=progress, formats=formats)
    finally:
        if drawer is not None:
            drawer.close()


def _fly(drawer, model_args, hover, frequency_hz, mean_stroke_deg, pitch_deg, speed_m_s, ramp, longitudinal,
         steps_per_beat, method, duration_ms, out, progress, formats=("png",)):
    """guf fly's work, with the figure drawn by ``drawer`` (a started guf.plots.DrawingProcess, or None) in
    each of ``formats`` (trajectory.png, trajectory.pdf, ...), titled with the run and its outcome."""
    import math

    from guf.io import atomic_write_netcdf_arrays, check_result_folder, result_folder
    from guf.plant.forces import cached_hover_trim, check_state
    from guf.plant.flyplant import FlyPlant, initial_state
    from guf.plant.kinematics import WingCommand
    from guf.plant.simulate import fly_records, trajectory_variables
    from guf.plots import plot_trajectory, trajectory_title

    (coefficients,) = model_args
    check_state(speed_m_s, 0.0, pitch_deg)
    check_result_folder(out)  # before the work
    model = _model(coefficients, 20)
    if hover:
        trim = cached_hover_trim(model)
        if not trim.found:
            raise GufError(trim.message)
        cmd, pitch, ramp = trim.command, trim.pitch, False
    else:
        cmd, pitch = WingCommand.from_edge(frequency_hz=frequency_hz, mean_stroke_deg=mean_stroke_deg), math.radians(pitch_deg)
    plant = FlyPlant(model=model, longitudinal=longitudinal, steps_per_beat=steps_per_beat, method=method, ramp=ramp)
    # the run as named arrays, written as fly()'s Dataset would be (the same bytes) without importing xarray
    variables, attrs = trajectory_variables(*fly_records(plant, cmd, duration_ms, initial_state(
        velocity_m_s=(speed_m_s, 0.0, 0.0), pitch=pitch), progress=progress))
    with result_folder(out) as tmp:  # trajectory.nc and trajectory.png appear together (or the old pair stays)
        atomic_write_netcdf_arrays(tmp / "trajectory.nc", variables, attrs)
        wrote = f"{out / 'trajectory.nc'}"
        if drawer is not None:
            try:
                drawer.submit(plot_trajectory, {k: a for k, (_, a, _) in variables.items()},
                              str(tmp / "trajectory.png"), title=trajectory_title(attrs), formats=formats)
                drawer.result()
            except BaseException:
                drawer.kill()  # before the unfinished set is removed
                raise
            wrote += " and " + ", ".join(str(out / f"trajectory.{f}") for f in formats)
    if attrs["status"] != "ok":  # the outcome is the news: printed even with --quiet
        click.echo(f"{attrs['status_message']}; wrote {wrote}")
        sys.exit(1)
    info(f"{attrs['status_message']}; wrote {wrote}")


def _design_model(pitch_damping: bool = False):
    from guf.design.averaged import LongitudinalModel

    return LongitudinalModel(pitch_damping=pitch_damping)


@app.command("trim")
@click.option("--speed-m-s", type=float, required=True, help="Desired forward speed (m/s), 0-0.6.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (paper units: mm, ms, rad, kHz).")
@click.option("--plot", type=click.Path(path_type=Path), default=None, help="Write a Bode plot of H_v_theta here.")
@click.option("--pitch-damping", is_flag=True, help="Fit the wings' pitch-rate dependence too (beyond the paper).")
@click.option("--six-dof", is_flag=True,
              help="Trim and linearise the full model's 6-DOF wingbeat average instead (12 states; lateral and "
                   "longitudinal modes, decoupling).")
def trim_cmd(speed_m_s, as_json, plot, pitch_damping, six_dof):
    """Trim and linearise the stroke-averaged design model at a forward speed (paper eqs. 10-11)."""
    from guf.design.linear import linearisation_at

    if six_dof:
        return _trim_six_dof(speed_m_s, as_json, plot, pitch_damping)
    _check_plot(plot)
    lin = linearisation_at(_design_model(pitch_damping), speed_m_s)
    d = lin.to_dict()
    if plot is not None:
        from guf.plots import plot_bode

        plot_bode(lin.H_v_theta(), plot, title=f"H_v_theta at {speed_m_s:g} m/s")
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    op = d["operating_point"]
    click.echo(f"trim at {speed_m_s:g} m/s: theta {op['theta_deg']:.3f} deg, phi {op['phi_deg']:.3f} deg, "
               f"f {op['f_hz']:.2f} Hz")
    click.echo("eigenvalues (1/ms): " + ", ".join(f"{a:+.4f}{b:+.4f}j" for a, b in d["eigenvalues"]))
    h = d["H_v_theta"]
    click.echo(f"H_v_theta: gain {h['gain']:.4f}; zeros " + ", ".join(f"{a:+.4f}" for a, _ in h["zeros"])
               + "; poles " + ", ".join(f"{a:+.4f}{b:+.4f}j" for a, b in h["poles"]))


def _trim_six_dof(speed_m_s, as_json, plot, pitch_damping):
    """``guf trim --six-dof``: guf.design.sixdof.sixdof_report at one speed, as JSON or a short summary."""
    if plot is not None or pitch_damping:
        raise GufError("--plot and --pitch-damping belong to the longitudinal design model, not to --six-dof")
    from guf.design.sixdof import check_speed, sixdof_report
    from guf.plant.model import FlyModel

    check_speed(speed_m_s)
    d = sixdof_report(FlyModel(), speed_m_s)
    d["guf_version"] = __version__
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    t = d["trim"]
    click.echo(f"6-DOF trim at {speed_m_s:g} m/s: f {t['frequency_hz']:.3f} Hz, mean stroke "
               f"{t['mean_stroke_deg']:.3f} deg, pitch {t['pitch_deg']:.3f} deg; residual longitudinal "
               f"{t['longitudinal_residual']:.2g}, lateral {t['lateral_residual']:.2g}")
    for name in ("lateral", "longitudinal"):
        ev = d[f"{name}_eigenvalues"]
        click.echo(f"{name} eigenvalues (1/ms): " + ", ".join(f"{a:+.4f}{b:+.4f}j" for a, b in ev))
    click.echo(f"decoupling (largest cross entry / block norm): {d['decoupling']:.3g}")


@app.command("envelope")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@click.option("--plot", type=click.Path(path_type=Path), default=None, help="Write the trim-vs-speed figure here.")
@click.option("--max-speed-m-s", type=float, default=0.5, show_default=True, help="Highest speed trimmed.")
@click.option("--points", type=click.IntRange(3, 200), default=11, show_default=True)
def envelope_cmd(as_json, plot, max_speed_m_s, points):
    """Trim across forward speeds and the feedforward fits of paper eqs. 15-16."""
    import numpy as np

    from guf.design.linear import envelope

    _check_plot(plot)
    if not math.isfinite(max_speed_m_s):
        raise GufError(f"--max-speed-m-s {max_speed_m_s!r} is not a finite number")
    env = envelope(_design_model(), np.linspace(0.0, max_speed_m_s, points))
    if plot is not None:
        from guf.plots import plot_envelope

        plot_envelope(env, plot)
    d = env.to_dict()
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    for t in d["trims"]:
        click.echo(f"{t['speed_m_s']:.3f} m/s: theta {t['theta_deg']:7.3f} deg  phi {t['phi_deg']:7.3f} deg  "
                   f"f {t['f_hz']:7.2f} Hz")
    ff = d["feedforward"]
    click.echo(f"phi*(v) = {ff['phi_rad']}; f*(v) = {ff['f_khz']}; theta*(v) = {ff['theta_rad']} (polyval order)")


class _RunGroup(click.Group):
    """``guf run CONFIG.toml`` runs a config; ``guf run NAME ...`` the named experiments."""

    def resolve_command(self, ctx, args):
        if args and args[0] not in self.commands and (args[0].endswith(".toml") or Path(args[0]).is_file()):
            return "config", self.commands["config"], args
        return super().resolve_command(ctx, args)

    def format_usage(self, ctx, formatter):
        formatter.write_usage(ctx.command_path, "CONFIG.toml [--out DIR] | COMMAND [ARGS]...")


@app.group("run", cls=_RunGroup)
def run_group():
    """Closed-loop experiments: a config file (guf run CONFIG.toml --out DIR; `guf config default` prints the
    paper's), or a named experiment."""


def _free_words(s: dict) -> str:
    """The free-flight figures of a summary for the one-line outcome ('' outside free flight)."""
    ff = s.get("free_flight")
    if not ff or "max_abs_roll_deg" not in ff:
        return ""
    return (f"; free flight on {ff['rate_sensor']}: max roll {ff['max_abs_roll_deg']:.1f} deg, heading error "
            f"{ff['max_abs_yaw_error_deg']:.1f} deg, side drift {ff['side_drift_mm']:.1f} mm")


def _run_and_write(cfg, out, progress, formats=("png",)):
    """Run a config, write its folder and print its one-line outcome (the one door of every experiment);
    ``formats``: the figures' file formats (--format)."""
    from guf.experiments import run as runner

    out = _check_out(out or Path("results") / cfg.name)
    kw = {} if tuple(formats) == ("png",) else {"formats": tuple(formats)}
    res = runner.run_and_write(cfg, out, progress=progress and not quiet(), **kw)
    s = res.summary
    if res.status != "ok":
        click.echo(f"{cfg.name}: {res.message}; the data up to there are in {out}/", err=True)
        sys.exit(1)
    if "peak_deg" in s:
        p = s["perturbation"]
        info(f"{cfg.name}: {res.message}; a {p['pulse_ms']:g} ms {p['axis']} pulse of {p['amplitude_uNm']:.4g} "
             f"uN*m: peak {s['peak_deg']:.1f} deg, latency {s['latency_ms']:.1f} ms, corrected in "
             f"{s['correction_time_ms']:.1f} ms ({p['rate_sensor']} rate sensing, {p['commands']} commands); "
             f"wrote {out}/")
        return
    a = s.get("after_settle", {})
    step = s.get("step", {}).get("full_model", {})
    rise = step.get("rise_time_ms")
    info(f"{cfg.name}: {res.message}; after {cfg.analysis.settle_ms:g} ms tracking rms "
         f"{s['tracking_rms_m_s']:.4f} m/s (mean true error {a.get('true_error_mean_m_s', float('nan')):+.4f}, "
         f"estimate error {a.get('estimate_error_mean_m_s', float('nan')):+.4f} m/s)"
         + (f", rise {rise:.0f} ms" if rise else "") + f", max |z_dot| {s['max_abs_z_dot_m_s']:.3f} m/s"
         + _free_words(s) + f"; wrote {out}/")


@run_group.command("config", hidden=True)
@click.argument("config_file", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder (default: results/<config name>).")
@click.option("--progress/--no-progress", default=True, show_default=True)
@_format_option
def run_config_cmd(config_file, out, progress, formats):
    """Run the experiment a TOML config describes: results.nc, summary.json, config.toml, report.md, figures."""
    from guf.experiments.config import load

    _run_and_write(load(config_file), out, progress, formats)


@app.group("config")
def config_group():
    """Experiment configs (TOML): the default, checks and the JSON Schema."""


@config_group.command("default")
@click.option("--preset", type=click.Choice(["paper", "step", "free_flight", "hover", "perturb"]), default="paper", show_default=True,
              help="The experiment preset to print.")
@click.option("--comments", is_flag=True,
              help="Comment every section and field: its description, unit, limits and default (the same "
                   "config: the comments change nothing a run reads).")
def config_default(preset, comments):
    """Print the default config (the paper's experiment) or another preset as TOML."""
    from guf.experiments.presets import preset as make

    cfg = make(preset)
    preamble = (f"The preset {preset!r} of guf {__version__} (guf config default --preset {preset} --comments). "
                "Run it: guf run FILE.toml --out DIR; check an edited copy: guf config check FILE.toml; the JSON "
                "Schema of every field: guf config schema. Units are in the field names.")
    click.echo(cfg.to_toml(comments=True, preamble=preamble) if comments else cfg.to_toml(), nl=False)


@config_group.command("schema")
@click.option("--out", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="Write the schema to this file instead of printing it.")
def config_schema(out):
    """The JSON Schema of a config file (every section and field: type, limits, default, description), for
    editors and validators; TOML configs read as JSON data against it."""
    from guf.experiments.config import ExperimentConfig

    if out is not None:
        if out.is_dir():
            raise GufError(f"--out {str(out)!r} is a folder; give a file name such as {str(out / 'schema.json')!r}")
        _check_out(out.parent if str(out.parent) else Path("."), what="--out's folder")
    text = json.dumps(ExperimentConfig.json_schema(), indent=2) + "\n"
    if out is None:
        click.echo(text, nl=False)
        return
    from guf.io import atomic_write_text

    atomic_write_text(out, text)
    info(f"wrote {out}")


@config_group.command("check")
@click.argument("config_file", type=click.Path(path_type=Path, dir_okay=False))
def config_check(config_file):
    """Validate a config and print it resolved (every default filled in). A file whose top level has a
    [world] table is checked as a world (guf.vision.world.spec): its meshes and images loaded, its free space
    tried, its arrays compiled, and one line printed: its objects, triangles, images, luminance range and
    free space."""
    from guf.experiments.config import load

    if _is_task_file(config_file):
        from guf.learn.config import load as load_task

        cfg = load_task(config_file)
        click.echo(f"# {config_file}: a valid learning task ({cfg.task.kind}, "
                   f"{'6 DOF' if cfg.task.six_dof else 'planar'}; guf learn)")
        from guf.learn.ars import config_text

        click.echo(config_text(cfg), nl=False)
        return
    if _is_world_file(config_file):
        from guf.vision.world.spec import load_world

        world = load_world(config_file)
        click.echo(f"# {config_file}: {world.summary()}")
        return
    cfg = load(config_file)
    click.echo(f"# {config_file}: valid; run key {cfg.key()}")
    click.echo(cfg.to_toml(), nl=False)


def _is_task_file(path) -> bool:
    """True if ``path`` is readable TOML whose top level has a [task] table (a learning task, guf.learn.config)."""
    import tomllib

    try:
        return isinstance(tomllib.loads(Path(path).read_bytes().decode("utf-8")).get("task"), dict)
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return False


def _is_world_file(path) -> bool:
    """True if ``path`` is readable TOML whose top level has a [world] table (a world file, not a config);
    anything unreadable is left to the config loader, which names the problem."""
    import tomllib

    from guf.vision.world.spec import is_world_data

    try:
        return is_world_data(tomllib.loads(Path(path).read_bytes().decode("utf-8")))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return False


@app.command("sweep")
@click.argument("sweep_file", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder (default: results/sweeps/<sweep name>); a rerun into it finishes the sweep.")
@click.option("--workers", type=click.IntRange(1, 256), default=2, show_default=True,
              help="Local Dask workers (one process each).")
@click.option("--scheduler", type=str, default=None, help="Address of an existing Dask scheduler (tcp://host:port).")
@click.option("--shared-fs/--no-shared-fs", default=True, show_default=True,
              help="Workers write result files into OUT themselves (needs OUT on a filesystem they share); "
                   "--no-shared-fs sends results back to this driver to write.")
@click.option("--progress/--no-progress", default=True, show_default=True)
@_format_option
def sweep_cmd(sweep_file, out, workers, scheduler, shared_fs, progress, formats):
    """Run a sweep of configs on Dask; reruns compute only the missing runs. Writes runs/, sweep.nc, sweep.png."""
    from guf.experiments.sweep import load_spec, run_sweep

    from guf.experiments.sweep import check_scheduler_address

    if scheduler is not None:
        check_scheduler_address(scheduler)
    spec, folder = load_spec(sweep_file)
    out = _check_out(out or Path("results") / "sweeps" / spec.name)
    res = run_sweep(spec, out, folder=folder, workers=workers, scheduler=scheduler, progress=progress,
                    log=_sweep_log, shared_fs=shared_fs, formats=formats)
    d = res.to_dict()
    info(f"{spec.name}: {d['runs']} runs ({d['computed']} computed, {d['reused']} reused); status "
         + ", ".join(f"{k} {v}" for k, v in sorted(d["status"].items())) + f"; wrote {out}/")
    if res.lost:
        for L in res.lost[:5]:
            click.echo(f"guf: lost run {L['key']} {L['coords']}: {L['error']}", err=True)
        click.echo(f"guf: error: {len(res.lost)} runs lost; rerun the same command to retry them", err=True)
        sys.exit(1)


def _sweep_log(message: str) -> None:
    """A sweep's log line on stderr: its progress lines ("sweep 'name': ...") are informational (--quiet
    drops them); its notes (mixed guf versions, a figure not drawn) always print."""
    if message.startswith("sweep "):
        info(message, err=True)
    else:
        click.echo(message, err=True)


def _preset_options(f):
    """The options `guf run paper` and `guf run step` share: edge-unit overrides of the preset's config."""
    opts = [
        click.option("--speed-m-s", type=float, default=None, help="Set point after the step (m/s)."),
        click.option("--step-at-ms", type=float, default=None, help="Time of the step (ms)."),
        click.option("--duration-ms", type=float, default=None, help="Simulated time (ms)."),
        click.option("--smoothing-ms", type=float, default=None,
                     help="First-order shaping of the step (0 = the bare step; docs/controller.md says why)."),
        click.option("--control-dt-ms", type=float, default=None, help="Controller step (ms)."),
        click.option("--commands", type=click.Choice(["period", "wingbeat"]), default=None,
                     help="Wing commands changed every control period or latched once per wingbeat (default: "
                          "the preset's: period for paper and step, wingbeat in free flight)."),
        click.option("--six-dof", is_flag=True, default=None, help="Leave out-of-plane motion free."),
        click.option("--preset", "design", type=click.Choice(["guf", "paper"]), default=None,
                     help="Controller: designed on guf's model, or the paper's printed gains and fits."),
        click.option("--vision-hz", type=float, default=None, help="Vision update rate (Hz)."),
        click.option("--forward-lowpass-ms", type=float, default=None,
                     help="First-order lag on the visual forward-speed estimate (0 = none)."),
        click.option("--settle-ms", type=float, default=None,
                     help="Tracking errors are measured after this time (ms; default 3000)."),
        click.option("--progress/--no-progress", default=True, show_default=True),
        _format_option,
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _preset_config(name, sensors, kw, extra=None):
    from guf.experiments.presets import preset

    fields = {"speed_m_s": "reference.speed_m_s", "step_at_ms": "reference.step_at_ms", "duration_ms": "duration_ms",
              "smoothing_ms": "reference.smoothing_ms", "control_dt_ms": "controller.control_dt_ms",
              "six_dof": "plant.six_dof", "design": "controller.preset", "forward_lowpass_ms": "sensors.forward_lowpass_ms",
              "settle_ms": "analysis.settle_ms", "commands": "controller.commands"}
    over = {fields[k]: v for k, v in kw.items() if k in fields and v is not None}
    if kw.get("vision_hz") is not None:
        over["sensors.vision_rate_hz"] = kw["vision_hz"]
    if sensors is not None:
        over["sensors.kind"] = sensors
    return preset(name, **over, **(extra or {}))


@run_group.command("step")
@click.option("--sensors", type=click.Choice(["ideal", "vision"]), default=None,
              help="Velocity sensors (default: ideal, the true velocities).")
@_preset_options
@click.option("--out", type=click.Path(path_type=Path), default=Path("results/step"), show_default=True)
def run_step(sensors, out, progress, **kw):
    """The preset 'step': the paper's step in forward speed with ideal sensors, on the full flapping model and
    the stroke-averaged and linear models (guf config default --preset step prints its config)."""
    _run_and_write(_preset_config("step", sensors, kw), out, progress, kw["formats"])


@run_group.command("paper")
@click.option("--sensors", type=click.Choice(["vision", "ideal"]), default=None,
              help="Velocity sensors (default: vision, the fly's eye in the corridor).")
@_preset_options
@click.option("--out", type=click.Path(path_type=Path), default=Path("results/paper"), show_default=True)
def run_paper_cmd(sensors, out, progress, **kw):
    """The preset 'paper': the paper's vision-guided step in forward speed (Figs. 8-9) with report.md; exactly
    `guf run` of `guf config default`."""
    _run_and_write(_preset_config("paper", sensors, kw), out, progress, kw["formats"])


def _free_options(f):
    """The option of the free-flight presets: rate sensing."""
    f = click.option("--sensors", "rates", type=click.Choice(["halteres", "ideal"]), default=None,
                     help="Body-rate sensing: the haltere model (default) or the true rates and attitude.")(f)
    return f


def _free_config(name, rates, kw):
    return _preset_config(name, None, kw, {"free_flight.rate_sensor": rates} if rates is not None else {})


@run_group.command("free-flight")
@_free_options
@_preset_options
@click.option("--out", type=click.Path(path_type=Path), default=Path("results/free_flight"), show_default=True)
def run_free_flight(rates, out, progress, **kw):
    """The preset 'free_flight': the paper's step (ideal velocity sensing) flown free in 6 DOF on haltere rate
    sensing, with a roll-rate kick of 0.01 rad/ms at t = 0 (docs/free_flight.md)."""
    _run_and_write(_free_config("free_flight", rates, kw), out, progress, kw["formats"])


@run_group.command("hover")
@_free_options
@_preset_options
@click.option("--out", type=click.Path(path_type=Path), default=Path("results/hover"), show_default=True)
def run_hover(rates, out, progress, **kw):
    """The preset 'hover': free flight at hover for 5 s on haltere rate sensing."""
    _run_and_write(_free_config("hover", rates, kw), out, progress, kw["formats"])


@run_group.command("perturb")
@click.option("--axis", type=click.Choice(["roll", "pitch", "yaw"]), required=True, help="Body axis of the pulse.")
@click.option("--angle-deg", type=float, required=True,
              help="Peak deflection the 5 ms torque pulse is scaled to give (deg).")
@click.option("--sensors", type=click.Choice(["halteres", "ideal"]), default="halteres", show_default=True,
              help="Body-rate sensing: the haltere model, or the true rates and attitude.")
@click.option("--commands", type=click.Choice(["wingbeat", "period"]), default="wingbeat", show_default=True,
              help="Wing commands latched once per wingbeat, or changed every control period.")
@click.option("--amplitude-uNm", "amplitude", type=float, default=None,
              help="Use this pulse amplitude (uN*m) instead of scaling it to --angle-deg.")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder (default: results/perturb_<axis>_<angle>deg_<sensors>).")
@click.option("--progress/--no-progress", default=True, show_default=True)
@_format_option
def run_perturb(axis, angle_deg, sensors, commands, amplitude, out, progress, formats):
    """A torque pulse about one body axis, scaled to a peak deflection, and the free-flying fly's correction:
    summary.json gives peak_deg, latency_ms, correction_time_ms and status; perturbation.png the angle and
    the corrective wing asymmetry (Beatus 2015, Whitehead 2015, Ristroph 2010; docs/free_flight.md)."""
    from guf.experiments import perturb

    perturb.check_request(axis, angle_deg)
    cfg = perturb.perturb_config(axis, angle_deg, sensors, commands, amplitude)
    out = _check_out(out or Path("results") / cfg.name)
    if amplitude is None:
        amplitude, _ = perturb.scale_pulse(axis, angle_deg, sensors, commands)
        cfg = perturb.perturb_config(axis, angle_deg, sensors, commands, amplitude)
    _run_and_write(cfg, out, progress, formats)


@app.command("design")
@click.option("--preset", type=click.Choice(["guf", "paper"]), default="guf", show_default=True)
@click.option("--control-dt-ms", type=float, default=1.0, show_default=True,
              help="Controller step: its sample-and-hold delay is taken off the delay margins.")
@click.option("--commands", type=click.Choice(["period", "wingbeat"]), default="period", show_default=True,
              help="Commands latched once per wingbeat: half a beat more comes off the delay margins.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def design_cmd(preset, control_dt_ms, commands, as_json):
    """The nested controller: design and margins of every loop (paper section III.C)."""
    from guf.design.controller import analysis
    from guf.experiments.run import design_of

    if not (math.isfinite(control_dt_ms) and 0.05 <= control_dt_ms <= 20.0):
        raise GufError(f"--control-dt-ms {control_dt_ms!r} must be a number of ms in [0.05, 20] (as "
                       "controller.control_dt_ms)")
    d = design_of(preset)
    a = analysis(d, dt=control_dt_ms, wingbeat_hold=commands == "wingbeat")
    if as_json:
        click.echo(json.dumps(a, indent=2, default=float))
        return
    dd = a["design"]
    click.echo(f"{preset} design at {dd['design_speed_m_s']} m/s: d = {dd['d']}, C_theta = {dd['C_theta']['K']:.4f} "
               f"(s + {d.z})/(s + {d.p}), C_x = {d.ki:.5f}/s, k_z = {d.kz}")
    for k in ("pitch_loop", "pitch_loop_all_closed", "speed_loop", "altitude_loop"):
        m = a[k]
        click.echo(f"  {k:22s} stable={m['closed_loop_stable']} phase margins {['%.1f' % p for p in m['phase_margins_deg']]} deg "
                   f"delay margin {m['delay_margin_ms'] if m['delay_margin_ms'] is None else round(m['delay_margin_ms'], 2)} ms")
    click.echo(f"  step: rise {a['step']['rise_time_ms']} ms, settling {a['step']['settling_time_ms']} ms")


@report.command("forces")
@click.option("--out", type=click.Path(path_type=Path), default=Path("results/forces"), show_default=True,
              help="Output folder.")
@click.option("--coefficients", type=COEF_SETS, default="fmech", show_default=True, help="Default coefficient set.")
@_format_option
def report_forces(out, coefficients, formats):
    """Hover trims for both coefficient sets, force breakdowns and figures."""
    from guf.experiments.forces_report import forces_report

    _check_out(out)
    s = forces_report(out, model=_model(coefficients, 20), formats=formats)
    for cs, d in s["coefficient_sets"].items():
        h = d["hover_trim"]
        info(f"{cs:>14}: {h['message']}; f = {h['frequency_hz']:.2f} Hz, mean stroke {h['mean_stroke_deg']:.2f} deg, "
             f"pitch {h['pitch_deg']:.2f} deg")
    info(f"wrote {out}/")


@app.group("vision")
def vision_group():
    """Motion vision: EMDs, matched filters, velocity estimates."""


@vision_group.command("calibrate")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output folder.")
@click.option("--eye-map", type=click.Path(path_type=Path, exists=True, dir_okay=False), default=None,
              help="CSV of receptor unit vectors (default: the 642-facet icosphere).")
@click.option("--acceptance-deg", type=float, default=7.53, show_default=True)
@click.option("--tau-ms", type=float, default=35.0, show_default=True, help="EMD delay time constant.")
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="A progress bar over the recordings (the calibration takes minutes).")
@_format_option
def vision_calibrate(out, eye_map, acceptance_deg, tau_ms, progress, formats):
    """Build the matched filters and velocity fits and draw the paper's Figs. 5-7 (minutes: 41 recordings of
    the corridor through the eye, and the eye's render table filled on the way)."""
    from guf.vision.calibrate import calibrate
    from guf.vision.emd import EMDParams
    from guf.vision.eye import Eye

    from guf.cli.eye import load_eye_map

    _check_out(out)
    eye = load_eye_map(eye_map, acceptance_deg) if eye_map else Eye.icosphere(acceptance_deg=acceptance_deg)
    r = calibrate(out, eye=eye, emd=EMDParams(tau=tau_ms), progress=progress, figures=formats)
    info(f"forward fit a={r['fit_x']['a']:.4f} b={r['fit_x']['b']:.3f} (monotonic to {r['fit_x']['v_max_m_s']:.3f} m/s); "
         f"largest error near 0.25 m/s {r['max_error_near_operating_point_m_s']:.4f} m/s; "
         f"vertical estimate moves {r['vertical_change_with_forward_speed_m_s']:.4f} m/s with forward speed; wrote {out}/")


def _register_vision():
    from guf.cli.eye import eye as _eye

    app.add_command(_eye)


_register_vision()


def _register_animate():
    """guf animate RESULT.nc --out FLY.mp4 and guf eye movie (guf.cli.animate over guf.experiments.animate)."""
    from guf.cli.animate import animate_cmd, eye_movie_cmd
    from guf.cli.eye import eye as _eye

    app.add_command(animate_cmd)
    _eye.add_command(eye_movie_cmd)


_register_animate()


def _register_learn():
    """guf learn CONFIG --out DIR and guf tasks (guf.cli.learn over guf.learn)."""
    from guf.cli.learn import learn_cmd, tasks_cmd

    app.add_command(learn_cmd)
    app.add_command(tasks_cmd)


_register_learn()


#: commands after which the console script leaves without tearing the interpreter down (numba's and LLVM's
#: module cleanup takes 0.2 s; these commands have closed every file they wrote, and start no services)
FAST_EXIT = frozenset({"run", "fly"})


#: OS errors that name a path the user gave (bad input, exit 2); other OS errors (a full disk, an I/O error)
#: are a run that failed (exit 1)
_INPUT_OS_ERRORS = (FileNotFoundError, FileExistsError, PermissionError, IsADirectoryError, NotADirectoryError)


def _one_line(text) -> str:
    """``text`` on one line (white space runs, newlines included, become one space)."""
    return " ".join(str(text).split())


def _os_message(e: OSError) -> str:
    """An OSError as 'reason: path' (the errno prefix dropped)."""
    names = [str(f) for f in (e.filename, e.filename2) if f is not None]
    reason = e.strerror or type(e).__name__
    return f"{reason}: " + " -> ".join(repr(n) for n in names) if names else f"{reason} ({e})"


def _classify(e: BaseException) -> tuple[str, int]:
    """The one-line message and the exit code of an exception that reached the edge."""
    if isinstance(e, click.ClickException):
        return e.format_message(), e.exit_code or 2
    if isinstance(e, _EndOfInput):
        return f"a file or input ended unexpectedly (EOFError: {e})", 1
    if isinstance(e, GufError):
        return str(e), 2
    if isinstance(e, UnicodeDecodeError):
        return f"not UTF-8 text ({e.reason} at byte {e.start}; {e.encoding} codec)", 2
    if isinstance(e, _INPUT_OS_ERRORS):
        return _os_message(e), 2
    if isinstance(e, OSError):
        return f"{_os_message(e)} (OS error)", 1
    return f"unexpected {type(e).__name__}: {e} (guf --debug ... shows the traceback)", 1


#: click's exception for a command group called without a command (click >= 8.2; older click prints the
#: help and exits 0 itself)
_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())


def _run_app(argv) -> int:
    """Run the click app; the exit code. A command group alone (``guf``, ``guf config``) prints its help on
    stdout (exit 0). Every exception becomes one line ``guf: error: ...`` on stderr (exit 2: bad input:
    usage, config, paths, decoding; exit 1: a run or the program failed; 130: interrupted), or with
    ``--debug`` its traceback. --quiet lasts for this invocation only."""
    _EDGE["debug"] = False
    try:
        return _run_app_once(argv)
    finally:
        _set_quiet(False)


def _run_app_once(argv) -> int:
    import traceback

    try:
        rv = app.main(args=argv, prog_name="guf", standalone_mode=False)
    except click.exceptions.Exit as e:
        return e.exit_code
    except _NO_ARGS_IS_HELP as e:
        click.echo(e.ctx.get_help())
        return 0
    except (click.exceptions.Abort, KeyboardInterrupt) as e:
        cause = e.__cause__ if isinstance(e, click.exceptions.Abort) else e
        if isinstance(cause, EOFError):  # click's Abort for an EOFError outside a command (e.g. a prompt)
            msg, code = f"a file or input ended unexpectedly (EOFError: {cause})", 1
        else:
            click.echo("guf: interrupted (result files are written whole or not at all; a sweep resumes when "
                       "rerun)", err=True)
            return 130
    except SystemExit:
        raise
    except Exception as e:  # noqa: BLE001 - the edge: every error is one line (or a traceback with --debug)
        if _EDGE["debug"] and not isinstance(e, click.exceptions.UsageError):
            traceback.print_exception(e)
        msg, code = _classify(e)
    else:
        return rv if isinstance(rv, int) else 0
    click.echo(f"guf: error: {_one_line(msg)}", err=True)
    return code


def _one_line_warnings() -> None:
    """Show warnings (e.g. guf.io.CacheWarning: a damaged cache entry rebuilt) as one line each on stderr,
    ``guf: warning: ...``, without Python's source-line echo."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        (file or sys.stderr).write(f"guf: warning: {text}\n")

    warnings.showwarning = show


def main(argv: Optional[list[str]] = None) -> None:
    """Entry point of the console script: one-line errors, non-zero exit codes (raises SystemExit)."""
    if argv is None:  # the console script (tests calling main(argv) keep their own warning capture)
        _one_line_warnings()
    try:
        code = _run_app(argv)
    except SystemExit as e:  # a command's own exit code (e.g. 1: a run that lost control)
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    args = sys.argv[1:] if argv is None else argv
    command = next((a for a in args if not a.startswith("-")), None)  # after the global flags (-q, --debug)
    if argv is None and command in FAST_EXIT:
        sys.stdout.flush()
        sys.stderr.flush()
        import os

        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    main()
