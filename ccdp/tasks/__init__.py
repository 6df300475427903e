"""MuJoCo tasks as batched TorchRL environments (see :mod:`ccdp.tasks.base`)."""

from ccdp.tasks.base import Demonstration, Outcome, TaskEnv
from ccdp.tasks.demonstrator import ScriptedDemonstrator
from ccdp.tasks.registry import TaskInfo, make_env, register_task, registered_tasks, task_class, task_info

from ccdp.tasks import button_pressing, door_opening, reach2d  # noqa: F401,E402  (registers the built-in tasks)

__all__ = [
    "Demonstration", "Outcome", "TaskEnv", "ScriptedDemonstrator", "TaskInfo",
    "make_env", "register_task", "registered_tasks", "task_class", "task_info",
]
