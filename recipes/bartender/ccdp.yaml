# Default CCDP recipe, chosen on the val split (README, issue 11): the paper's composition below, plus candidate
# chunks (ccdp/candidates.py): 8 pours per scene at every step, the one the history expert (which sees the last
# pour) finds most likely kept, and the filled cups' recovery terms averaged (reduce: mean) instead of summed.
# Both keep a leaky recovery term from sending the pour off the cups (training seed 2, quick: val 0.14 ->
# 0.82 -> 0.98; seeds 0, 1: 1.00). The paper's plain composition is ccdp_paper.yaml.
# CCDP on bartender: ε̂ = prior + w_s·(state − prior) + w_h·(history − prior) + Σ_filled w_z·(recovery(z_i) − prior)
# The memory records the cups already filled (TaskEnv.memory_records = "subgoal"), z = where the pour
# landed; the recovery expert steers the next pour away from them. The history term stays on (a fill is
# not a failure to stop following).
task: bartender
method: ccdp
seed: 0
horizon: {history: 2, predict: 8, execute: 4}
demos: {episodes: 300}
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
    - {expert: recovery, foreach: failures, weight: 1.0, reduce: mean}   # val: seed 2 0.82 -> 0.98 with it (README)
failures: {feature: final_state, delta_z: 0.3, max_failures: 8}
candidates: {count: 8, reject: false, keep: likely, expert: history, when: always}   # val (README)
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 6, batch_size: 100}
quick:   # fast (README, quick scale): 256³ nets, 3000 steps, DDIM 25 steps
  demos: {episodes: 150}
  experts: {prior: {hidden: [256, 256, 256]}, state: {hidden: [256, 256, 256]}, history: {hidden: [256, 256, 256]},
            recovery: {hidden: [256, 256, 256], train: {steps: 2000}}}
  train: {steps: 3000}
  sampler: {type: ddim, steps: 25, eta: 0.0}
