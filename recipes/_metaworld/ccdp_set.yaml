# CCDP on a Meta-World task, as on the paper tasks: prior + state + one set-conditioned recovery term
# ε_recovery(a | x, {z_1 … z_N}) (residual on the prior), without candidate chunks. Key feature z = where the
# attempt ended (final_state: the hand for reach, the object otherwise). Unlike the paper tasks the recovery
# expert also sees the observation: a chunk's waypoints depend on where the hand and the object are.
method: ccdp_set
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 256, 256]}
  state: {type: mlp, conditions: [observation], hidden: [256, 256, 256]}
  recovery:
    type: set_mlp
    conditions: [failure_set, observation]
    hidden: [256, 256, 256]
    set_hidden: 128
    residual: prior
    zero_init: true
    train: {lr: 3.0e-3, steps: 3000}
    data: {source: recovery, feature: final_state, delta_z: 0.3, delta_x: 0.05,
           states: 300, actions_per_state: 40, w_s: 1.0, state_noise: 0.01, set_size: 8, sets_per_state: 8}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}
failures: {feature: final_state, delta_z: 0.3, max_failures: 22}
quick:
  experts: {recovery: {train: {steps: 1500}}}
