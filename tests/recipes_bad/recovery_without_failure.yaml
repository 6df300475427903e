# expect: experts.recovery.data.source
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  recovery: {type: mlp, conditions: [observation], data: {source: recovery, delta_z: 0.3}}
graph: {base: prior, terms: [recovery]}
