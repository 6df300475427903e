# Default CCDP recipe, chosen on the val split (README, "Issue targets", OP): a set-conditioned recovery expert
# ε_recovery(a | {z_1 … z_N}) in one composed term, instead of the paper's one term per failure summed
# (ccdp_summed.yaml, the former default): with two baskets full the summed terms put releases back into a full
# one, the set expert has seen such sets (val, training seeds 0 / 1 / 2: 1.00 / 0.99 / 1.00; summed, seeds 0 / 1: 0.93 / 0.85).
# Plus candidate chunks: 16 chunks per scene at every placement, the one the composed graph finds most likely
# kept (the likelihood drops the chunks that release between two baskets). The paper's plain composition is
# ccdp_paper.yaml.
# Key feature z = the final state, (x, y) where the cube came to rest (the height is left out: inside a
# basket it only says how full the basket was; ccdp/tasks/object_packing/__init__.py). A failure is a cube
# left on a full basket's stack or on the table; the memory lasts the whole episode (all twelve placements).
task: object_packing
method: ccdp
seed: 0
horizon: {history: 0, predict: 8, execute: 8}
demos: {episodes: 300}
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 512, 1024]}
  state: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
  recovery:
    type: set_mlp       # one network for the whole failure memory (ccdp/experts/set_recovery.py)
    conditions: [failure_set]
    hidden: [256, 512, 1024]
    set_hidden: 64
    residual: prior     # ε_recovery = ε_prior (frozen) + Δ
    zero_init: true
    train: {steps: 3000}
    data: {source: recovery, feature: final_state, delta_z: 0.3, delta_x: 0.05,
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01, set_size: 4, sets_per_state: 8}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: final_state, delta_z: 0.3, max_failures: 8}
candidates: {count: 16, reject: false, keep: likely, expert: graph, when: always}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 4000, batch_size: 1024, lr: 3.0e-3}   # 1000 x 256: 23 % of DP's releases between baskets, 4000 x 1024: 0 % (README)
eval: {episodes: 100, max_attempts: 20, batch_size: 100}
quick:
  demos: {episodes: 150}
  train: {steps: 1000, batch_size: 256}   # the former budget, for the quick reproduction's 15 min (README)
  candidates: null   # quick experts interpolate too much for it to help (val, seed 0, summed terms: 0 % with 16 or without) at ~8x the evaluation
