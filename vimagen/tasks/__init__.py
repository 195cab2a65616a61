"""Task registry: importing this package registers every task module."""
from .base import TASKS, PlaceGoal, SceneError, Task, register_task
from . import follow_order, rotate, sweep_without_exceeding, visual_manipulation  # noqa: F401  (registration)

__all__ = ["TASKS", "PlaceGoal", "SceneError", "Task", "register_task"]
