# ccdp_paper on metaworld_push: ../_metaworld/ccdp_paper.yaml over this task's base.
extends: [_base.yaml, ../_metaworld/ccdp_paper.yaml]
