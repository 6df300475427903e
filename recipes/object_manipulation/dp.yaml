# DP on object_manipulation (paper §V-C): one diffusion policy on [observation, history]; failures are
# ignored. The demonstrations use one-arm / two-arm / push 70 / 20 / 10 % (the cheapest primitive that
# lifts the demonstrated mass), so DP samples one-arm most of the time whatever failed before. Budget 3
# attempts; test masses light / medium / heavy 0.10 / 0.15 / 0.75 (calibrated so that this DP succeeds
# with probability 0.40: ccdp/tasks/object_manipulation/__init__.py).
# Departure from Table I: p = 8 (= L, one chunk is one whole attempt), not 4: with p = 4 the second chunk of
# an attempt, sampled mid-motion, broke the grasp (quick DP* test success 0.02 with p = 4, 0.60 with p = 8; README).
task: object_manipulation
method: dp
seed: 0
horizon: {history: 2, predict: 8, execute: 8}        # H, L (Table I); p = 8 (see above)
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation, history], hidden: [256, 512, 1024]}
graph: policy
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddim, steps: 10, eta: 0.0}   # DDIM 10: see the README (val-state label shares; 10x cheaper)
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 3, batch_size: 100}
quick:
  demos: {episodes: 300}
  train: {steps: 1500}
