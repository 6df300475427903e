# Default CCDP recipe, chosen on the val split (README, issues 10 and 11): the composition of the paper with
# ONE set-conditioned recovery term ε_recovery(a | {z_1 … z_N}) (ccdp/experts/set_recovery.py) instead of one
# term per failure, and candidate chunks (ccdp/candidates.py): after a failure, 16 chunks per scene, those
# whose classified primitive failed already dropped, the one the composed graph finds most likely kept. The
# paper's plain composition is ccdp_paper.yaml; ccdp_set.yaml is this recipe without candidates.
task: object_manipulation
method: ccdp
seed: 0
horizon: {history: 2, predict: 8, execute: 8}
demos: {episodes: 300}
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 512, 1024]}
  state: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
  recovery:
    type: set_mlp          # one network for the whole failure memory (ccdp/experts/set_recovery.py)
    conditions: [failure_set]
    hidden: [256, 512, 1024]
    set_hidden: 64
    residual: prior
    zero_init: true
    train: {steps: 3000}
    data: {source: recovery, feature: primitive, delta_z: 0.5, delta_x: 0.05,
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01, set_size: 2, sets_per_state: 8}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: primitive, delta_z: 0.5, max_failures: 4}
candidates: {count: 16, keep: likely, expert: graph}   # val, seed 0: 0.98 (implicit 0.95) vs 0.75 (0.88) without
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddim, steps: 10, eta: 0.0}   # DDIM 10: see the README (val-state label shares; 10x cheaper)
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 3, batch_size: 100}
quick:
  demos: {episodes: 300}
  train: {steps: 1500}
  experts:
    recovery:
      train: {steps: 1500}
      data: {states: 60, actions_per_state: 40}
