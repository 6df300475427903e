# CCDP (ccdp.yaml) with a key feature learned from the demonstrations instead of the hand-given one (the action):
# z = E(chunk), the code of a chunk autoencoder whose decoder also sees the state (ccdp/experts/key_encoder.py),
# scaled so that δ_z = 1 is the demonstrations' near / far boundary. No task code. The demonstrations press
# one button anywhere in a continuous range, so that boundary says little about when two presses are one:
# δ_z = 0.25 was chosen on 100 val scenarios (0.1: 80, 0.25: 88, 0.5: 87, 1.0: 71; docs/results/history.md).
extends: ccdp.yaml
method: ccdp_learned
experts: {recovery: {data: {feature: learned, delta_z: 0.25}}}
failures: {feature: learned, delta_z: 0.25}
quick:   # its own sampling side, from `ccdp tune` on training seed 1's learned run, 29 trials (val 0.83 -> 0.92);
         # checked on seeds 0 and 2's val: 86 / 92 against 88 / 86 (docs/results/history.md)
  graph:
    terms:
      - {expert: state, weight: 1.21}
      - {expert: recovery, weight: {value: 0.0, after_failure: 0.321}}
  failures: {delta_z: 0.432}
  candidates: {count: 16}
  sampler: {steps: 32}
