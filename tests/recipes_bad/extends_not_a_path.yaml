# expect: extends
extends: {file: base.yaml}
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation], hidden: [8]}
graph: policy
