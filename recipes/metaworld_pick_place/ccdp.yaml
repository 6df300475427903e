# ccdp on metaworld_pick_place: ../_metaworld/ccdp.yaml (candidate chunks) over this task's ccdp_set.yaml.
extends: [ccdp_set.yaml, ../_metaworld/ccdp.yaml]
