"""``guf learn`` and ``guf tasks``: learning on guf's Gymnasium tasks (a thin layer over guf.learn)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click


@click.command("learn")
@click.argument("config")
@click.option("--out", type=click.Path(path_type=Path), required=True,
              help="Output folder: policy.json, curve.nc, curve.png, summary.json, config.toml, checkpoint.npz.")
@click.option("--resume", is_flag=True, help="Continue the run whose checkpoint is in --out (same config).")
@click.option("--iterations", type=click.IntRange(1, 100000), default=None,
              help="Override learner.iterations (a resumed run goes on to this many).")
@click.option("--threads", type=click.IntRange(1, 256), default=None,
              help="Threads of the compiled batch of flies (default: learner.threads, else every core).")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def learn_cmd(config, out, resume, iterations, threads, progress, as_json):
    """Learn a linear policy for the task CONFIG (a task TOML file, or a registered task such as
    guf/HoverPlanar-v0) by augmented random search, evaluating it on fixed episodes as it goes; exit 1 if the
    task is not solved when the run stops."""
    from guf.learn.ars import learn
    from guf.progress import quiet
    from guf.learn.config import config_of

    cfg = config_of(config)  # a bad config is one line before any work
    s = learn(cfg, out, resume=resume, progress=progress, threads=threads, iterations=iterations)
    if as_json:
        click.echo(json.dumps(s, indent=2))
    e = s["final_evaluation"]
    line = (f"{s['task']}: {s['status']} after {s['iterations']} iterations ({s['episodes']} episodes, "
            f"{s['simulated_s']:.0f} s of flight) in {s['wall_s']:.1f} s on {s['threads']} threads; evaluation: "
            f"{e['solved_fraction']:.0%} of {s['evaluation_episodes']} episodes solved, mean return "
            f"{e['mean_return']:.1f}; wrote {out}/")
    if s["status"] != "solved":  # the outcome is the news: printed even with --quiet
        if not as_json:
            click.echo(line)
        sys.exit(1)
    if not as_json and not quiet():  # the informational line, silenced by --quiet
        click.echo(line)


@click.command("tasks")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def tasks_cmd(as_json):
    """List the Gymnasium tasks guf registers (gymnasium.make("guf/<name>")): plant, observation and action."""
    from guf.learn.config import TASKS, task_config

    rows = []
    for name in TASKS:
        c = task_config(name)
        rows.append({"id": f"guf/{name}", "kind": c.task.kind, "six_dof": c.task.six_dof,
                     "observation": list(c.observation.sources), "duration_ms": c.task.duration_ms,
                     "control": c.task.control})
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    for r in rows:
        click.echo(f"{r['id']:<28} {r['kind']:<12} {'6 DOF' if r['six_dof'] else 'planar':<7} "
                   f"obs: {'+'.join(r['observation']):<16} {r['duration_ms']:.0f} ms, one action per "
                   f"{'wingbeat' if r['control'] == 'wingbeat' else 'control step'}")
