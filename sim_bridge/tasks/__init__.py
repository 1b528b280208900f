"""The paper's four benchmark tasks (OS, OP, CP, PB): config, seeded randomized reset, predicates.

`make_task(name, world, seed)` is what `SimWorld.reset(task=...)` calls: it clears nothing itself
(the world has already removed the previous task's bodies and homed the robot), builds the task's
objects with the seed's randomization and returns the `Task`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sim_bridge.config import ConfigError
from sim_bridge.tasks.base import State, Task
from sim_bridge.tasks.cabinet_place import CabinetPlaceTask
from sim_bridge.tasks.config import TASK_NAMES, Range, TaskConfig, config_from_dict, load_task_config
from sim_bridge.tasks.object_stack import ObjectStackTask
from sim_bridge.tasks.open_place import OpenPlaceTask
from sim_bridge.tasks.pour_ball import PourBallTask

if TYPE_CHECKING:
    from sim_bridge.world import SimWorld

TASK_CLASSES: dict[str, type[Task]] = {"OS": ObjectStackTask, "OP": OpenPlaceTask, "CP": CabinetPlaceTask,
                                       "PB": PourBallTask}


def make_task(name: str, world: SimWorld, seed: int = 0, config: TaskConfig | None = None) -> Task:
    """Build task `name` in `world` (objects appended to world.task_bodies) and return it."""
    if name not in TASK_CLASSES:
        raise ConfigError(f"task: unknown task name {name!r} (expected one of {', '.join(TASK_NAMES)})")
    config = config or load_task_config(name)
    return TASK_CLASSES[name](world=world, config=config, seed=seed)


__all__ = ["TASK_NAMES", "TASK_CLASSES", "ConfigError", "Range", "State", "Task", "TaskConfig", "config_from_dict",
           "load_task_config", "make_task"]
