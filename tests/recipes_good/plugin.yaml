# An expert type from a user module: plugin_expert_mod registers 'linear_test'.
task: reach2d
plugins: [plugin_expert_mod]
experts:
  prior: {type: mlp, conditions: [], hidden: [16]}
  linear: {type: linear_test, conditions: [observation]}
graph:
  base: prior
  terms: [{expert: linear, weight: 1.5}]
sampler: {type: ddim, steps: 4, eta: 0.0}
diffusion: {schedule: cosine, steps: 20}
