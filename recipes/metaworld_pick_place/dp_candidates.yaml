# DP at CCDP's compute on metaworld_pick_place.
extends: [dp.yaml, ../_metaworld/dp_candidates.yaml]
