# DP* on reach2d: the policy is conditioned on the demonstrator's goal label (the region);
# after a failure a selector picks, at random, a goal that has not failed yet.
task: reach2d
method: dp_star
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [128, 128, 128]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
# 6000 steps, quick and full (was 3000 / 2000 quick): val, CCDP seed 0, 1000 episodes: 0.86 vs 0.82 at 2000 —
# the shorter training left 1.7 % of first targets off every goal disc, a tail the avoidance renormalizes
# to 8.8 % by the third attempt (README, reach2d). Every reach2d method trains as long.
train: {steps: 6000, batch_size: 256, lr: 1.0e-2}
eval: {episodes: 100, max_attempts: 3, batch_size: 100}
quick:
  demos: {episodes: 200}
  eval: {episodes: 100}
