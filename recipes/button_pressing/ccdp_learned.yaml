# CCDP (ccdp.yaml) with a key feature learned from the demonstrations instead of the hand-given one (the action):
# z = E(chunk), the code of a chunk autoencoder whose decoder also sees the state (ccdp/experts/key_encoder.py),
# scaled so that δ_z = 1 is the demonstrations' near / far boundary. No task code. The demonstrations press
# one button anywhere in a continuous range, so that boundary says little about when two presses are one:
# δ_z = 0.25 was chosen on 100 val scenarios, with the expert of the time (0.1: 80, 0.25: 88, 0.5: 87, 1.0: 71;
# docs/results/history.md).
# The code is the press point turned and scaled (benchmarks/studies/learned_code_geometry.py), so the set
# expert compares each failure with the noisy chunk in the code's space (offset: code): its hole ratio is
# 0.05-0.07 there, against 0.39 with the action-space offset a^k - z_i (docs/results/history.md).
extends: ccdp.yaml
method: ccdp_learned
experts: {recovery: {offset: code, data: {feature: learned, delta_z: 0.25}}}
failures: {feature: learned, delta_z: 0.25}
quick:   # its own sampling side, from `ccdp tune` on training seed 2's learned run, 60 trials (val 0.85 -> 0.96);
         # checked on seeds 0 and 1's val: 90 / 90 against 91 / 87 (docs/results/history.md)
  graph:
    terms:
      - {expert: state, weight: 0.321}
      - {expert: recovery, weight: {value: 0.0, after_failure: 0.499}}
  failures: {delta_z: 0.283}
  candidates: {count: 8}
  sampler: {steps: 32}
