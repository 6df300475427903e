# EXPERIMENTAL — CCDP with a composed NOT (paper §VI "NOT Operation"; Liu et al. 2022 report it unstable):
# instead of a recovery expert trained on FAR pairs (‖z − z^f‖² > δ_z, composed with AND), the "near" expert
# is trained on CLOSE pairs (‖z − z^f‖² < δ_z: it samples around a failure) and is subtracted:
#   ε̂ = prior + w_s·(state − prior) − Σ_failures w_z·(near(z_i) − prior)
# Kept for comparison only (benchmarks/studies/avoidance.py); not a default.
extends: _base.yaml
method: ccdp_not
experts:
  prior: {type: mlp, conditions: [], hidden: [128, 128, 128]}
  state: {type: mlp, conditions: [observation], hidden: [128, 128, 128]}
  near:
    type: mlp
    conditions: [failure]
    hidden: [128, 128, 128]
    data: {source: recovery, mode: near, feature: action, delta_z: 0.3, delta_x: 0.05,
           states: 200, actions_per_state: 20, w_s: 0.8, state_noise: 0.01}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: near, foreach: failures, op: not, weight: 1.0}
failures: {feature: action, delta_z: 0.3, max_failures: 8}
train: {steps: 3000}
quick:
  demos: {}   # merges nothing: places train after demos in the quick section
  train: {steps: 2000}
