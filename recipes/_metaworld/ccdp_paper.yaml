# The paper's composition on a Meta-World task (eq. 5: every weight 1, one recovery term per failure, DDPM 100
# steps), the recovery expert conditioned on one failure's final state.
method: ccdp_paper
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 256, 256]}
  state: {type: mlp, conditions: [observation], hidden: [256, 256, 256]}
  recovery:
    type: mlp
    conditions: [observation, failure]
    hidden: [256, 256, 256]
    residual: prior
    zero_init: true
    train: {lr: 3.0e-3, steps: 3000}
    data: {source: recovery, feature: final_state, delta_z: 0.3, delta_x: 0.05,
           states: 300, actions_per_state: 40, w_s: 1.0, state_noise: 0.01}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: final_state, delta_z: 0.3, max_failures: 22}
quick:
  experts: {recovery: {train: {steps: 1500}}}
