"""Meta-World v3 tasks with the goal hidden (the optional ``metaworld`` extra; README, "Meta-World").

Importing this package mends Meta-World for MuJoCo 4 (:mod:`ccdp.tasks.metaworld.compat`) and registers
``metaworld_reach``, ``metaworld_push`` and ``metaworld_pick_place``.
"""

from ccdp.tasks.metaworld import tasks  # noqa: F401  (registers the tasks)
