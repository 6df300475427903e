# expect: task_args.foo
task: reach2d
task_args: {foo: 1}
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
