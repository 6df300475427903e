# metaworld_pick_place (Meta-World pick-place-v3, goal hidden): what every method shares.
extends: ../_metaworld/_base.yaml
task: metaworld_pick_place
eval: {max_attempts: 10}   # the exact avoidance target reaches 0.92 (ideal_search.goal_box_curves)
