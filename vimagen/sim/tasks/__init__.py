"""Task registry: importing this package imports every task module in it, and each registers itself."""
import importlib
import pkgutil

from vimagen.sim.tasks.base import TASKS, PlaceGoal, SceneError, Task, register_task

for _module in sorted(m.name for m in pkgutil.iter_modules(__path__)):
    if _module != "base":
        importlib.import_module(f"{__name__}.{_module}")

__all__ = ["TASKS", "PlaceGoal", "SceneError", "Task", "register_task"]
