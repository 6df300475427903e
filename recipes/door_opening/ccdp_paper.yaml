# The paper's plain composition (eq. 5: every weight 1, Table I's δ_z, DDPM 100 steps): the baseline
# beside ccdp.yaml, the setting chosen on the val split (docs/results/history.md).
# CCDP on door_opening (paper eq. 5):
#   ε̂ = prior + w_s·(state − prior) + w_h·(history − prior) + Σ_failures w_z·(recovery(z_i) − prior)
# with w_h = 1 before the first failure and 0 after it (§IV-B: do not follow a failed history).
# Key feature z = the 8-waypoint action chunk; the recovery expert learns, from data synthesized with
# prior + w_s·(state − prior) (§IV-C), to sample chunks further than δ_z from a failed one.
extends: _base.yaml
method: ccdp_paper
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
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01,
           sampler: {type: ddpm}}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: history, weight: {value: 1.0, after_failure: 0.0}}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: action, delta_z: 0.3, max_failures: 8}
quick:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
  experts:
    prior: {activation: silu}
    state: {activation: silu}
    history: {activation: silu}
    recovery: {activation: silu}
