# reach2d: what every method shares. Each method file extends this one (or another method) and states only
# what differs; a file whose name starts with _ is a base, not a method.
task: reach2d
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
demos: {episodes: 300}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 6000, batch_size: 256, lr: 1.0e-2}   # at both sizes (docs/results/history.md, reach2d)
eval: {episodes: 100, max_attempts: 3, batch_size: 100}
quick:
  demos: {episodes: 200}
  eval: {episodes: 100}
