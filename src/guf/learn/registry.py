"""The tasks guf registers with Gymnasium (``guf/<name>``), importing nothing but gymnasium: guf/__init__.py
calls :func:`~guf.learn.registry.register_tasks` once both guf and gymnasium are imported, whichever comes first."""

from __future__ import annotations

#: registered task name (gymnasium id guf/<name>) -> its TOML file in guf/learn/tasks
TASKS = {
    "HoverPlanar-v0": "hover_planar.toml",
    "Hover6DOF-v0": "hover_6dof.toml",
    "SpeedTrackingPlanar-v0": "speed_planar.toml",
    "PerturbationPlanar-v0": "perturbation_planar.toml",
    "Perturbation6DOF-v0": "perturbation_6dof.toml",
    "CorridorVisionPlanar-v0": "corridor_vision_planar.toml",
}


def register_tasks() -> None:
    """Register every task of :data:`~guf.learn.registry.TASKS` as ``guf/<name>`` with its single and vector
    entry points
    (guf.learn.env; idempotent)."""
    import gymnasium as gym

    for name in TASKS:
        tid = f"guf/{name}"
        if tid not in gym.registry:
            gym.register(id=tid, entry_point="guf.learn.env:make_env",
                         vector_entry_point="guf.learn.env:make_vector_env", kwargs={"task": tid})
