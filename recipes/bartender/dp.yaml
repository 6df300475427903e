# DP on bartender (paper §V-E): one diffusion policy on [observation, history]. The fills are not observed;
# the H = 2 history shows only where the last pour went.
task: bartender
method: dp
seed: 0
horizon: {history: 2, predict: 8, execute: 4}        # H, L, p (Table I); one executed chunk is one pour
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation, history], hidden: [256, 512, 1024]}
graph: policy
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}   # Table I trains 100 epochs of batch 64; we train by steps
eval: {episodes: 100, max_attempts: 6, batch_size: 100}
quick:   # fast (README, quick scale): 256³ nets, 3000 steps, DDIM 25 steps
  demos: {episodes: 150}
  experts: {policy: {hidden: [256, 256, 256]}}
  train: {steps: 3000}
  sampler: {type: ddim, steps: 25, eta: 0.0}
