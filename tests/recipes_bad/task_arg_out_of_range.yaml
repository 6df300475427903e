# expect: task_args.objects
task: object_packing
task_args: {objects: 13}
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
