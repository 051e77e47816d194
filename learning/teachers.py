"""The hand-written searchers a recipe imitates, by name (each also a baseline of ``load_policy``).

The frontier searchers (``baselines.py``) plan on a map of their own; the ``planner`` teachers
(``planner_teacher.py``) act from the student's own memory, so what they do is what the student
could have known.
"""

from __future__ import annotations

from .baselines import FrontierConfig, FrontierPolicy
from .planner_teacher import PlannerTeacher, PlannerTeacherConfig

TEACHERS = ("frontier", "frontier-simple", "frontier-smooth", "planner", "planner-forward")
"""The searchers ``make_teacher`` builds."""


def make_teacher(name: str, cfg=None) -> FrontierPolicy | PlannerTeacher:
    """The searcher the CPU recipe imitates (``Config.teacher``); ``planner`` keeps the memory
    of recipe ``cfg`` (default: ``cpu()``'s)."""
    if name == "frontier":
        return FrontierPolicy()
    if name == "frontier-simple":
        return FrontierPolicy(FrontierConfig(walk_pan=0.0, lateral=False))
    if name == "frontier-smooth":  # the memory recipe's teacher: smooth, re-planned every step
        return FrontierPolicy(
            FrontierConfig(walk_pan=0.0, lateral=False, smooth=True, replan_every=1)
        )
    if name in ("planner", "planner-forward"):  # acts from the student's own memory
        sized = {} if cfg is None or not cfg.memory_size else {
            "memory_size": cfg.memory_size, "memory_cell": cfg.memory_cell}  # fmt: skip
        return PlannerTeacher(PlannerTeacherConfig(**sized, lateral=name == "planner"))
    raise ValueError(f"unknown teacher {name!r}: use one of {', '.join(TEACHERS)}")
