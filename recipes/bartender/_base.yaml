# bartender: what every method shares. Each method file extends this one (or another method) and states
# only what differs; a file whose name starts with _ is a base, not a method.
task: bartender
seed: 0
horizon: {history: 2, predict: 8, execute: 4}        # H, L, p (Table I); one executed chunk is one pour
demos: {episodes: 300}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}   # Table I trains 100 epochs of batch 64; we train by steps
eval: {episodes: 100, max_attempts: 6, batch_size: 100}
quick:   # fast (docs/results/history.md, quick scale): 256³ nets (in each method's quick experts), 3000 steps, DDIM 25 steps
  demos: {episodes: 150}
  train: {steps: 3000}
  sampler: {type: ddim, steps: 25, eta: 0.0}
