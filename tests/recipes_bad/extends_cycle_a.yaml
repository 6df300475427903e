# expect: extends
# extends a recipe that extends this one back
extends: extends_cycle_b.yaml
task: reach2d
