# expect: sampler.corrector.particles
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
sampler: {type: ddpm, corrector: {type: smc, particles: 1000000000}}
