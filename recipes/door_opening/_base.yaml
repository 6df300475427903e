# door_opening: what every method shares. Each method file extends this one (or another method) and states
# only what differs; a file whose name starts with _ is a base, not a method.
task: door_opening
seed: 0
horizon: {history: 2, predict: 8, execute: 8}       # H, L, p (Table I)
demos: {episodes: 400}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: dpm_solver, steps: 16}   # chosen on the val split (docs/results/history.md); *_ddpm.yaml: the paper's 100-step DDPM
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}   # Table I trains 100 epochs of batch 32; we train by steps
eval: {episodes: 100, max_attempts: 5, batch_size: 100}
quick:
  demos: {episodes: 200}
  eval: {episodes: 100}
