# expect: plugins[1]
task: reach2d
plugins: [plugin_expert_mod, ccdp_no_such_plugin_module]
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
