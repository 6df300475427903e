# metaworld_push (Meta-World push-v3, goal hidden): what every method shares.
extends: ../_metaworld/_base.yaml
task: metaworld_push
eval: {max_attempts: 6}    # the exact avoidance target reaches 0.96 (ideal_search.goal_box_curves)
