# The former default CCDP recipe (up to 2026-12-21): the paper's composition, one recovery term per recorded
# failure, summed (eq. 5), plus candidate chunks: 16 chunks per scene at every placement, the one the composed
# graph finds most likely kept (the likelihood drops the chunks that release between two baskets). Test, three
# training seeds: 90-91 ± 4 against DP*'s 100; with two baskets full the summed terms put releases back into a
# full one (README, "Issue targets", OP). ccdp.yaml replaces the sum by a set-conditioned recovery expert.
# CCDP on object_packing (paper eq. 5, H = 0): ε̂ = prior + w_s·(state − prior) + Σ_failures w_z·(recovery(z_i) − prior)
# Key feature z = the final state, (x, y) where the cube came to rest (the height is left out: inside a
# basket it only says how full the basket was, and with it no demonstrated placement lay within delta_z of
# a failure into the same basket; ccdp/tasks/object_packing/__init__.py). A failure is a cube left on a
# full basket's stack, so the recovery expert learns to place elsewhere than z^f. The failure memory lasts
# the whole episode (all twelve placements, across the sub-goals).
task: object_packing
method: ccdp_summed
seed: 0
horizon: {history: 0, predict: 8, execute: 8}
demos: {episodes: 300}
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 512, 1024]}
  state: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
  recovery:
    type: mlp
    conditions: [failure]
    hidden: [256, 512, 1024]
    residual: prior     # ε_recovery = ε_prior (frozen) + Δ: the composed difference is Δ alone
    zero_init: true
    train: {steps: 3000}
    data: {source: recovery, feature: final_state, delta_z: 0.3, delta_x: 0.05,
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: final_state, delta_z: 0.3, max_failures: 8}
# val, training seeds 0 / 1 / 2: graph 0.99 / 0.89 / 0.93 against state 0.98 / — / 0.72 (seed 2's summed recovery
# terms leak into a full basket, which the state expert, blind to the failures, ranks first); 0.42 without (seed 0)
candidates: {count: 16, reject: false, keep: likely, expert: graph, when: always}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 4000, batch_size: 1024, lr: 3.0e-3}   # 1000 x 256: 23 % of DP's releases between baskets, 4000 x 1024: 0 % (README)
eval: {episodes: 100, max_attempts: 20, batch_size: 100}
quick:
  demos: {episodes: 150}
  train: {steps: 1000, batch_size: 256}   # the former budget, for the quick reproduction's 15 min (README)
  candidates: null   # quick experts interpolate too much for it to help (val, seed 0: 0 % with 16 or without) at ~8x the evaluation
