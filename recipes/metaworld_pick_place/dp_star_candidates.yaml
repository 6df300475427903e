# DP* at CCDP's compute on metaworld_pick_place.
extends: [dp_star.yaml, ../_metaworld/dp_star_candidates.yaml]
