# DP* on door_opening: the policy is also conditioned on the demonstrator's mechanism label (the region);
# after a failure the selector picks, uniformly, a mechanism that has not failed yet.
task: door_opening
method: dp_star
seed: 0
horizon: {history: 2, predict: 8, execute: 8}
demos: {episodes: 400}
experts:
  policy: {type: mlp, conditions: [observation, history, region], hidden: [256, 512, 1024]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}   # Table I trains 100 epochs of batch 32; we train by steps
eval: {episodes: 100, max_attempts: 5, batch_size: 100}
quick:
  demos: {episodes: 200}
  eval: {episodes: 100}
