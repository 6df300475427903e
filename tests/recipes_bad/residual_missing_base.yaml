# expect: experts.recovery.residual
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [observation]}
  recovery: {type: mlp, conditions: [failure], residual: priorr, data: {source: recovery, delta_z: 0.3}}
graph: {base: prior, terms: [state, {expert: recovery, foreach: failures}]}
