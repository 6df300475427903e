# DP* on object_manipulation: the policy is also conditioned on the demonstrator's primitive label (the
# region); after a failure the selector picks, uniformly, a primitive that has not failed yet, so it
# loses the demonstrated order (one-arm before two-arm before push). p = 8: see dp.yaml.
task: object_manipulation
method: dp_star
seed: 0
horizon: {history: 2, predict: 8, execute: 8}
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation, history, region], hidden: [256, 512, 1024]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddim, steps: 10, eta: 0.0}   # DDIM 10: see the README (val-state label shares; 10x cheaper)
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 3, batch_size: 100}
quick:
  demos: {episodes: 300}
  train: {steps: 1500}
