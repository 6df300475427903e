# The paper's plain composition (eq. 5: every weight 1, Table I's δ_z, DDPM 100 steps): the baseline
# beside ccdp.yaml, the setting chosen on the val split (docs/results/history.md).
# CCDP on reach2d: ε̂ = prior + w_s·(state − prior) + Σ_failures w_z·(recovery(z_i) − prior).
# The recovery expert learns, from data synthesized with prior + w_s·(state − prior), to sample
# actions whose key feature (the action) is further than δ_z from a failed one.
extends: _base.yaml
method: ccdp_paper
experts:
  prior: {type: mlp, conditions: [], hidden: [128, 128, 128]}
  state: {type: mlp, conditions: [observation], hidden: [128, 128, 128]}
  recovery:
    type: mlp
    conditions: [failure]
    hidden: [128, 128, 128]
    data: {source: recovery, feature: action, delta_z: 0.3, delta_x: 0.05,
           states: 200, actions_per_state: 20, w_s: 0.8, state_noise: 0.01}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: action, delta_z: 0.3, max_failures: 8}
