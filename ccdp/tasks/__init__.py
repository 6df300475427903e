"""MuJoCo tasks as batched TorchRL environments (see :mod:`ccdp.tasks.base`)."""

from ccdp.tasks.base import Demonstration, Outcome, TaskEnv
from ccdp.tasks.demonstrator import ScriptedDemonstrator
from ccdp.tasks.gym_task import GymTask
from ccdp.tasks.registry import TaskInfo, make_env, register_task, registered_tasks, task_class, task_info

# registers the built-in tasks
from ccdp.tasks import (bartender, button_pressing, door_opening, object_manipulation,  # noqa: F401,E402
                        object_packing, reach2d)

__all__ = [
    "Demonstration", "GymTask", "Outcome", "TaskEnv", "ScriptedDemonstrator", "TaskInfo",
    "make_env", "register_task", "registered_tasks", "task_class", "task_info",
]
