# The paper's plain composition (eq. 5: every weight 1, Table I's δ_z, DDPM 100 steps): the baseline
# beside recipes/door_opening/ccdp.yaml, the setting chosen on the val split (README, issue 10).
# CCDP on door_opening (paper eq. 5):
#   ε̂ = prior + w_s·(state − prior) + w_h·(history − prior) + Σ_failures w_z·(recovery(z_i) − prior)
# with w_h = 1 before the first failure and 0 after it (§IV-B: do not follow a failed history).
# Key feature z = the 8-waypoint action chunk; the recovery expert learns, from data synthesized with
# prior + w_s·(state − prior) (§IV-C), to sample chunks further than δ_z from a failed one.
task: door_opening
method: ccdp_paper
seed: 0
horizon: {history: 2, predict: 8, execute: 8}
demos: {episodes: 400}
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 512, 1024]}
  state: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
  history: {type: mlp, conditions: [history], hidden: [256, 512, 1024]}
  recovery:
    type: mlp
    conditions: [failure]
    hidden: [256, 512, 1024]
    residual: prior     # ε_recovery = ε_prior (frozen) + Δ: the composed difference is Δ alone
    zero_init: true     # Δ starts at 0
    train: {steps: 4000}
    data: {source: recovery, feature: action, delta_z: 0.3, delta_x: 0.05,
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: history, weight: {value: 1.0, after_failure: 0.0}}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: action, delta_z: 0.3, max_failures: 8}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}   # Table I trains 100 epochs of batch 32; we train by steps
eval: {episodes: 100, max_attempts: 5, batch_size: 100}
quick:
  demos: {episodes: 200}
  eval: {episodes: 100}
