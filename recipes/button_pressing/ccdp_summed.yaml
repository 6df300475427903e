# The former default CCDP recipe (up to 2026-12-21; ccdp.yaml replaces the sum by a set-conditioned recovery
# expert). Chosen on the val split then (README, issues 10, 11): the paper's composition (no variant tried — SMC, Langevin, DDIM,
# w_z, w_s, recovery δ_z — beat it beyond its interval; ccdp_paper.yaml is it alone), plus candidate chunks
# (ccdp/candidates.py): after a failure, 8 presses per scene, those within δ_z of a failed press dropped, the one
# the composed graph finds most likely kept (val, seed 0: 0.92, 12.49 presses vs 0.90, 14.20 without).
# CCDP on button_pressing (paper §V-B): ε̂ = prior + w_s·(state − prior) + Σ_failures w_z·(recovery(z_i) − prior).
# Key feature z = the action (the pressed target). The recovery expert learns, from data synthesized
# with prior + w_s·(state − prior) (§IV-C), to sample targets further than δ_z from a failed one.
task: button_pressing
method: ccdp_summed
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
demos: {episodes: 2000}
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 256, 256]}
  state: {type: mlp, conditions: [observation], hidden: [256, 256, 256]}
  recovery:
    type: mlp
    conditions: [failure]
    hidden: [256, 256, 256]
    residual: prior        # ε_recovery = ε_prior (frozen) + Δ: the composed difference is Δ alone
    zero_init: true        # Δ starts at 0
    offset_from: failure   # the net also sees a^k − z: the hole is a radial function of it
    train: {lr: 3.0e-3, steps: 20000}   # a hole this small needs long training (3000 steps: hole ratio 0.94)
    data: {source: recovery, feature: action, delta_z: 0.16, delta_x: 0.05,
           states: 1000, actions_per_state: 20, w_s: 0.8, state_noise: 0.01}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: action, delta_z: 0.16, max_failures: 30}
candidates: {count: 8, keep: likely, expert: graph}
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 3000, batch_size: 1024, lr: 1.0e-3}
eval: {episodes: 100, max_attempts: 30, batch_size: 100}
quick:
  candidates: {count: 4}   # val, seed 0: 0.85, 13.45 presses vs 0.82, 15.71 without; 8 would cost 2x the evaluation
  demos: {episodes: 1000}
  train: {steps: 1000}
  experts: {recovery: {train: {steps: 4000}}}
  eval: {episodes: 100}
