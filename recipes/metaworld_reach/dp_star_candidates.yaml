# DP* at CCDP's compute on metaworld_reach.
extends: [dp_star.yaml, ../_metaworld/dp_star_candidates.yaml]
