# dp_star on metaworld_pick_place: ../_metaworld/dp_star.yaml over this task's base.
extends: [_base.yaml, ../_metaworld/dp_star.yaml]
