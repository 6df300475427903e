# DP on button_pressing (paper §V-B): one diffusion policy on the state x_t (H = 0, L = p = 1).
# The observation (the finger at its rest pose) says nothing about the hidden button, so DP
# samples the demonstrated targets, uniform over the search square, and ignores its failures:
# it is a random search (0.732 success within 30 presses, benchmarks/ideal_button_search.py).
task: button_pressing
method: dp
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
demos: {episodes: 2000}
experts:
  policy: {type: mlp, conditions: [observation], hidden: [256, 256, 256]}
graph: policy
failures: {feature: action, delta_z: 0.16, max_failures: 30}   # recorded only to measure repeat_failure_rate
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 3000, batch_size: 1024, lr: 1.0e-3}
eval: {episodes: 100, max_attempts: 30, batch_size: 100}
quick:
  demos: {episodes: 1000}
  train: {steps: 1000}
  eval: {episodes: 100}
