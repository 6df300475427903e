# CCDP with a set-conditioned recovery expert: ε_recovery(a | {z_1 … z_N}) replaces the sum of one term per
# failure (which leaks as N grows). ccdp.yaml without its candidate chunks; the composition, key feature and
# recovery data otherwise as ccdp_paper.yaml's.
extends: _base.yaml
method: ccdp_set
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
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01, set_size: 4, sets_per_state: 8,
           sampler: {type: ddpm}}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: history, weight: {value: 1.0, after_failure: 0.0}}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: action, delta_z: 0.3, max_failures: 8}
quick:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
  experts:
    prior: {activation: silu}
    state: {activation: silu}
    history: {activation: silu}
    recovery: {activation: silu}
