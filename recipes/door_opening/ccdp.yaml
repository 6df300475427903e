# Default CCDP recipe, chosen on the val split (README, issues 10 and 11): the composition of the paper with
# ONE set-conditioned recovery term ε_recovery(a | {z_1 … z_N}) (ccdp/experts/set_recovery.py) instead of one
# term per failure, and candidate chunks (ccdp/candidates.py): after a failure, 8 chunks per scene, those
# within δ_z of a recorded failure dropped, the one the composed graph finds most likely kept. The paper's
# plain composition is ccdp_paper.yaml; ccdp_set.yaml is this recipe without candidates.
# CCDP on door_opening (paper eq. 5):
#   ε̂ = prior + w_s·(state − prior) + w_h·(history − prior) + Σ_failures w_z·(recovery(z_i) − prior)
# with w_h = 1 before the first failure and 0 after it (§IV-B: do not follow a failed history).
# Key feature z = the 8-waypoint action chunk; the recovery expert learns, from data synthesized with
# prior + w_s·(state − prior) (§IV-C), to sample chunks further than δ_z from a failed one.
task: door_opening
method: ccdp
seed: 0
horizon: {history: 2, predict: 8, execute: 8}
demos: {episodes: 400}
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 512, 1024]}
  state: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
  history: {type: mlp, conditions: [history], hidden: [256, 512, 1024]}
  recovery:
    type: set_mlp       # one network for the whole failure memory (ccdp/experts/set_recovery.py)
    conditions: [failure_set]
    hidden: [256, 512, 1024]
    set_hidden: 128
    residual: prior
    zero_init: true
    train: {steps: 4000}
    data: {source: recovery, feature: action, delta_z: 0.3, delta_x: 0.05,
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01, set_size: 4, sets_per_state: 8}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: history, weight: {value: 1.0, after_failure: 0.0}}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: action, delta_z: 0.3, max_failures: 8}
candidates: {count: 8, keep: likely, expert: graph}   # val, seed 0: 1.00 vs 0.91 without (README)
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}   # Table I trains 100 epochs of batch 32; we train by steps
eval: {episodes: 100, max_attempts: 5, batch_size: 100}
quick:
  demos: {episodes: 200}
  experts: {recovery: {train: {steps: 2000}}}   # val, seed 0: 0.81 at 2000 steps, 0.82 at 4000 (README)
  eval: {episodes: 100}
