# CCDP with a set-conditioned recovery expert: ε_recovery(a | {z_1 … z_N}) replaces the sum of one term per
# failure (which leaks as N grows; docs/results/history.md). ccdp.yaml without its candidate chunks.
# Key feature z = the action (the pressed target).
extends: _base.yaml
method: ccdp_set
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
    train: {lr: 3.0e-3, steps: 4000}   # at both sizes
    data: {source: recovery, feature: action, delta_z: 0.16, delta_x: 0.05,
           states: 500, actions_per_state: 40, w_s: 0.8, state_noise: 0.01, set_size: 24, sets_per_state: 8,
           sampler: {type: ddpm}}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: action, delta_z: 0.16, max_failures: 30}
quick:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
  experts:
    prior: {activation: silu}
    state: {activation: silu}
    recovery: {activation: silu, set_hidden: 64}   # 0.52x 128's step (benchmarks/set_expert_cost.py); val +1.7 [-2.6, +6.0] (history.md)
