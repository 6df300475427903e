# ccdp_set on metaworld_pick_place: ../_metaworld/ccdp_set.yaml over this task's base.
extends: [_base.yaml, ../_metaworld/ccdp_set.yaml]
