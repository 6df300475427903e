# The paper's plain composition on bartender, kept beside the default ccdp.yaml (which adds candidate chunks).
# CCDP on bartender: ε̂ = prior + w_s·(state − prior) + w_h·(history − prior) + Σ_filled w_z·(recovery(z_i) − prior)
# The memory records the cups already filled (TaskEnv.memory_records = "subgoal"), z = where the pour
# landed; the recovery expert steers the next pour away from them. The history term stays on (a fill is
# not a failure to stop following).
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
    residual: prior
    zero_init: true
    train: {steps: 3000}
    data: {source: recovery, feature: final_state, delta_z: 0.3, delta_x: 0.05,
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: history, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: final_state, delta_z: 0.3, max_failures: 8}
quick:
  demos: {}   # merges nothing: places experts after demos in the quick section; SiLU, as every quick expert
  experts: {prior: {hidden: [256, 256, 256], activation: silu}, state: {hidden: [256, 256, 256], activation: silu},
            history: {hidden: [256, 256, 256], activation: silu},
            recovery: {hidden: [256, 256, 256], activation: silu, train: {steps: 1500}}}   # val 100 = 100 with 2 000 (docs/results/history.md)
