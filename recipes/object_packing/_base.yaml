# object_packing: what every method shares. Each method file extends this one (or another method) and
# states only what differs; a file whose name starts with _ is a base, not a method.
task: object_packing
seed: 0
horizon: {history: 0, predict: 8, execute: 8}       # H, L, p (Table I)
demos: {episodes: 300}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: dpm_solver, steps: 16}   # chosen on the val split (docs/results/history.md); *_ddpm.yaml: the paper's 100-step DDPM
train: {steps: 4000, batch_size: 1024, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 20, batch_size: 100}
quick:
  demos: {episodes: 150}
  train: {steps: 1000, batch_size: 256}   # the former budget, for the quick reproduction's 15 min (docs/results/history.md)
