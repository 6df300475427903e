# metaworld_reach (Meta-World reach-v3, goal hidden): what every method shares.
extends: ../_metaworld/_base.yaml
task: metaworld_reach
eval: {max_attempts: 22}   # the exact avoidance target reaches 0.90 (ideal_search.goal_box_curves)
