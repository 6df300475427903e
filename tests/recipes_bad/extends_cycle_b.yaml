# expect: extends
# extends a recipe that extends this one back
extends: extends_cycle_a.yaml
experts:
  policy: {type: mlp, conditions: [observation], hidden: [8]}
graph: policy
