# DP on reach2d: one diffusion policy on the state; failures are ignored.
task: reach2d
method: dp
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation], hidden: [128, 128, 128]}
graph: policy
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 3000, batch_size: 256, lr: 1.0e-2}
eval: {episodes: 100, max_attempts: 3, batch_size: 100}
quick:
  demos: {episodes: 200}
  train: {steps: 2000}
  eval: {episodes: 100}
