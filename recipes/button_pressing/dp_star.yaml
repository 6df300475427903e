# DP* on button_pressing (paper §V-B): the search square is binned into a 5 x 5 grid; one expert
# is conditioned on [observation, region] (the region of each demonstrated target); at test time
# a selector picks, uniformly, a bin that has not failed yet and the expert samples a target in it.
# 5 x 5: a bin (0.2 x 0.2) is about the press footprint (a disc of radius 0.125, diameter 0.25),
# so one press covers most of its bin, and 25 bins fit in the 30-press budget (36 bins of k = 6 do
# not). With targets uniform in their bin this search finds the button in 84 % of scenarios
# (k = 4: 81 %, k = 6: 85 %; a Monte Carlo of the ideal selector that ships with no script here).
task: button_pressing
method: dp_star
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
demos: {episodes: 2000}
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [256, 256, 256]}
graph: policy
failures: {feature: region, delta_z: 0.16}   # delta_z: only for measuring repeat_failure_rate (in action space)
selector: {type: region, regions: grid, bins: [5, 5], mode: uniform}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 3000, batch_size: 1024, lr: 1.0e-3}
eval: {episodes: 100, max_attempts: 30, batch_size: 100}
quick:
  demos: {episodes: 1000}
  train: {steps: 1000}
  eval: {episodes: 100}
