# DP on object_manipulation (paper §V-C): one diffusion policy on [observation, history]; failures are
# ignored. The demonstrations use one-arm / two-arm / push 70 / 20 / 10 % (the cheapest primitive that
# lifts the demonstrated mass), so DP samples one-arm most of the time whatever failed before. Budget 3
# attempts; test masses light / medium / heavy 0.10 / 0.15 / 0.75 (calibrated so that this DP succeeds
# with probability 0.40: ccdp/tasks/object_manipulation.py).
task: object_manipulation
method: dp
seed: 0
horizon: {history: 2, predict: 8, execute: 4}        # H, L, p (Table I)
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation, history], hidden: [256, 512, 1024]}
graph: policy
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 3, batch_size: 100}
quick:
  demos: {episodes: 150}
  train: {steps: 1000}
