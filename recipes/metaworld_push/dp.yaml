# dp on metaworld_push: ../_metaworld/dp.yaml over this task's base.
extends: [_base.yaml, ../_metaworld/dp.yaml]
