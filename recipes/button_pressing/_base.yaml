# button_pressing: what every method shares. Each method file extends this one (or another method) and
# states only what differs; a file whose name starts with _ is a base, not a method.
task: button_pressing
seed: 0
horizon: {history: 0, predict: 1, execute: 1}       # H = 0, L = p = 1: one press is one action
demos: {episodes: 2000}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: dpm_solver, steps: 16}   # chosen on the val split (docs/results/history.md); *_ddpm.yaml: the paper's 100-step DDPM
train: {steps: 3000, batch_size: 1024, lr: 1.0e-3}
eval: {episodes: 100, max_attempts: 30, batch_size: 100}
quick:
  demos: {episodes: 1000}
  train: {steps: 1000}
  eval: {episodes: 100}
