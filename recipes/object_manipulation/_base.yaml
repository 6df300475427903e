# object_manipulation: what every method shares. Each method file extends this one (or another method) and
# states only what differs; a file whose name starts with _ is a base, not a method.
# Departure from Table I: p = 8 (= L, one chunk is one whole attempt), not 4: with p = 4 the second chunk of
# an attempt, sampled mid-motion, broke the grasp (docs/results/history.md).
task: object_manipulation
seed: 0
horizon: {history: 2, predict: 8, execute: 8}        # H, L (Table I); p = 8 (see above)
demos: {episodes: 300}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddim, steps: 10, eta: 0.0}   # DDIM 10: see docs/results/history.md (val-state label shares; 10x cheaper)
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 3, batch_size: 100}
quick:
  demos: {episodes: 300}
  train: {steps: 1500}
