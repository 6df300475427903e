# CCDP with a set-conditioned recovery expert: ε_recovery(a | {z_1 … z_N}) replaces the sum of one term per
# failure (which leaks as N grows). Otherwise ccdp.yaml.
# CCDP on reach2d: ε̂ = prior + w_s·(state − prior) + Σ_failures w_z·(recovery(z_i) − prior).
# The recovery expert learns, from data synthesized with prior + w_s·(state − prior), to sample
# actions whose key feature (the action) is further than δ_z from a failed one.
task: reach2d
method: ccdp_set
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
demos: {episodes: 300}
experts:
  prior: {type: mlp, conditions: [], hidden: [128, 128, 128]}
  state: {type: mlp, conditions: [observation], hidden: [128, 128, 128]}
  recovery:
    type: set_mlp       # one network for the whole failure memory (ccdp/experts/set_recovery.py)
    conditions: [failure_set]
    hidden: [128, 128, 128]
    set_hidden: 128
    data: {source: recovery, feature: action, delta_z: 0.3, delta_x: 0.05,
           states: 200, actions_per_state: 20, w_s: 0.8, state_noise: 0.01, set_size: 3, sets_per_state: 8}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: action, delta_z: 0.3, max_failures: 8}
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
