# The paper's plain composition (eq. 5: every weight 1, Table I's δ_z, DDPM 100 steps): the baseline
# beside ccdp.yaml, the setting chosen on the val split (docs/results/history.md).
# CCDP on button_pressing (paper §V-B): ε̂ = prior + w_s·(state − prior) + Σ_failures w_z·(recovery(z_i) − prior).
# Key feature z = the action (the pressed target). The recovery expert learns, from data synthesized
# with prior + w_s·(state − prior) (§IV-C), to sample targets further than δ_z from a failed one.
extends: _base.yaml
method: ccdp_paper
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 256, 256]}
  state: {type: mlp, conditions: [observation], hidden: [256, 256, 256]}
  recovery:
    type: mlp
    conditions: [failure]
    hidden: [256, 256, 256]
    residual: prior        # ε_recovery = ε_prior (frozen) + Δ: the composed difference is Δ alone
    zero_init: true        # Δ starts at 0
    offset_from: failure   # the net also sees a^k − z: the hole is a radial function of it
    train: {lr: 3.0e-3, steps: 20000}   # a hole this small needs long training
    data: {source: recovery, feature: action, delta_z: 0.16, delta_x: 0.05,
           states: 1000, actions_per_state: 20, w_s: 0.8, state_noise: 0.01,
           sampler: {type: ddpm}}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: action, delta_z: 0.16, max_failures: 30}
quick:
  train: {}   # merges nothing: places experts after train in the quick section
  experts:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
    prior: {activation: silu}
    state: {activation: silu}
    recovery: {activation: silu, train: {steps: 4000}}
