# DP* on bartender: the policy is also conditioned on the cup the demonstrator filled (its distance rank,
# the region); the selector picks, uniformly, a cup that is not in the memory (the memory records fills).
# No history condition: in the demonstrations the region is always the cup after the one the history shows,
# so at test time (the selector picks any open cup) the two conditions would contradict each other.
task: bartender
method: dp_star
seed: 0
horizon: {history: 2, predict: 8, execute: 4}
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [256, 512, 1024]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 6, batch_size: 100}
quick:   # fast (README, quick scale): 256³ nets, 3000 steps, DDIM 25 steps
  demos: {episodes: 150}
  experts: {policy: {hidden: [256, 256, 256]}}
  train: {steps: 3000}
  sampler: {type: ddim, steps: 25, eta: 0.0}
