# DP at CCDP's compute on metaworld_push.
extends: [dp.yaml, ../_metaworld/dp_candidates.yaml]
