# Meta-World tasks (ccdp/tasks/metaworld): what every method of every Meta-World task shares. A folder whose
# name starts with _ holds shared parts, not a task: each task's _base.yaml extends this file, and each of its
# method files extends [_base.yaml, ../_metaworld/<method>.yaml].
seed: 0
horizon: {history: 0, predict: 8, execute: 8}   # one attempt = one chunk of 8 end-effector waypoints
demos: {episodes: 300}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 3000, batch_size: 256, lr: 1.0e-3}
eval: {episodes: 100, batch_size: 100}
quick:
  demos: {episodes: 150}
  train: {steps: 1000}
  eval: {episodes: 100}
