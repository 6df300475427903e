# expect: extends
extends: no_such_base.yaml
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation], hidden: [8]}
graph: policy
