# CCDP with a set-conditioned recovery expert: ε_recovery(a | {z_1 … z_N}) replaces the sum of one term per
# failure (which leaks as N grows); the composition and recovery data otherwise as ccdp_paper.yaml's.
# ccdp.yaml is this recipe under the method name ccdp.
extends: _base.yaml
method: ccdp_set
experts:
  prior: {type: mlp, conditions: [], hidden: [128, 128, 128]}
  state: {type: mlp, conditions: [observation], hidden: [128, 128, 128]}
  recovery:
    type: set_mlp       # one network for the whole failure memory (ccdp/experts/set_recovery.py)
    conditions: [failure_set]
    hidden: [128, 128, 128]
    set_hidden: 128
    data: {source: recovery, feature: action, delta_z: 0.3, delta_x: 0.05,
           states: 200, actions_per_state: 20, w_s: 0.8, state_noise: 0.01, set_size: 3, sets_per_state: 8}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: action, delta_z: 0.3, max_failures: 8}
