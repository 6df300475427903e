# DP* on bartender: the policy is also conditioned on the cup the demonstrator filled (its distance rank,
# the region); the selector picks, uniformly, a cup that is not in the memory (the memory records fills).
task: bartender
method: dp_star
seed: 0
horizon: {history: 2, predict: 8, execute: 4}
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation, history, region], hidden: [256, 512, 1024]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 6, batch_size: 100}
quick:
  demos: {episodes: 150}
  train: {steps: 1000}
