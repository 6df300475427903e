# Default CCDP recipe, chosen on the val split (README, "Issue targets", BP): a set-conditioned recovery expert
# ε_recovery(a | {z_1 … z_N}) in one composed term, instead of the paper's one term per failure summed, which
# leaks 4–6× the product's mass at N = 16–30 (ccdp_summed.yaml, the former default; README, diagnosis), plus
# candidate chunks: after a failure, 8 presses per scene (quick: 4), those within δ_z of a failed press dropped,
# the one the composed graph finds most likely kept (val, training seed 0: quick 0.98, 11.34 presses; full 0.98,
# 12.00; the summed terms with the same candidates: quick 0.88, 13.44, full 0.92, 12.49). The recovery expert
# trains 4 000 steps at both sizes (quick, val: 2 000 steps 0.90). ccdp_set.yaml is the same without the candidates.
# Key feature z = the action (the pressed target).
task: button_pressing
method: ccdp
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
demos: {episodes: 2000}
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
    train: {lr: 3.0e-3, steps: 4000}   # full size, val (seed 0, K = 8 / 4): 0.98 / 0.90; 20 000 steps 0.89 / 0.92
    data: {source: recovery, feature: action, delta_z: 0.16, delta_x: 0.05,
           states: 500, actions_per_state: 40, w_s: 0.8, state_noise: 0.01, set_size: 24, sets_per_state: 8}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: action, delta_z: 0.16, max_failures: 30}
candidates: {count: 8, keep: likely, expert: graph}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 3000, batch_size: 1024, lr: 1.0e-3}
eval: {episodes: 100, max_attempts: 30, batch_size: 100}
quick:
  candidates: {count: 4}   # half the evaluation time of 8
  demos: {episodes: 1000}
  train: {steps: 1000}
  eval: {episodes: 100}
