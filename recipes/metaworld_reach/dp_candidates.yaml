# DP at CCDP's compute on metaworld_reach.
extends: [dp.yaml, ../_metaworld/dp_candidates.yaml]
