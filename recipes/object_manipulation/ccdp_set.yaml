# CCDP with a set-conditioned recovery expert: after one-arm AND two-arm failed, one network that has seen
# that set (the sum of two recovery terms rarely reaches push). ccdp.yaml without its candidate chunks; the
# key feature and recovery data as ccdp_paper.yaml's.
extends: _base.yaml
method: ccdp_set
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
quick:
  experts:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
    prior: {activation: silu}
    state: {activation: silu}
    recovery:
      activation: silu
      train: {steps: 1500}
      data: {states: 60, actions_per_state: 40}
