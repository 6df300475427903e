# DP* on object_packing: the policy is also conditioned on the demonstrator's basket label (the region);
# after a failure the selector picks, uniformly, a basket that has not failed yet (so it loses the
# demonstrated preference for near baskets: the implicit objective drops towards 1/3 per placement).
task: object_packing
method: dp_star
seed: 0
horizon: {history: 0, predict: 8, execute: 8}
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [256, 512, 1024]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 4000, batch_size: 1024, lr: 3.0e-3}   # 1000 x 256: 23 % of DP's releases between baskets, 4000 x 1024: 0 % (README)
eval: {episodes: 100, max_attempts: 20, batch_size: 100}
quick:
  demos: {episodes: 150}
  train: {steps: 1000, batch_size: 256}   # the former budget, for the quick reproduction's 15 min (README)
