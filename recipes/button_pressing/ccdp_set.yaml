# CCDP with a set-conditioned recovery expert: ε_recovery(a | {z_1 … z_N}) replaces the sum of one term per
# failure, which leaks 4–6× the product's mass at N = 16–30 (README, diagnosis). ccdp.yaml without its
# candidate chunks (quick, val, seed 0, the former encoder: 0.88, 13.42 presses against ccdp.yaml's 0.97, 12.40).
task: button_pressing
method: ccdp_set
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
demos: {episodes: 2000}
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 256, 256]}
  state: {type: mlp, conditions: [observation], hidden: [256, 256, 256]}
  recovery:
    type: set_mlp          # one network for the whole failure memory (ccdp/experts/set_recovery.py)
    conditions: [failure_set]
    hidden: [256, 256, 256]
    set_hidden: 128
    residual: prior        # ε_recovery = ε_prior (frozen) + Δ
    zero_init: true
    train: {lr: 3.0e-3, steps: 4000}   # as ccdp.yaml's
    data: {source: recovery, feature: action, delta_z: 0.16, delta_x: 0.05,
           states: 500, actions_per_state: 40, w_s: 0.8, state_noise: 0.01, set_size: 24, sets_per_state: 8}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: action, delta_z: 0.16, max_failures: 30}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 3000, batch_size: 1024, lr: 1.0e-3}
eval: {episodes: 100, max_attempts: 30, batch_size: 100}
quick:
  demos: {episodes: 1000}
  train: {steps: 1000}
  eval: {episodes: 100}
