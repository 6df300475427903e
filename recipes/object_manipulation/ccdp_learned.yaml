# CCDP (ccdp.yaml) with a key feature learned from the demonstrations instead of the hand-given one (the primitive, which the task's classifier labels):
# z = E(chunk), the code of a chunk autoencoder whose decoder also sees the state (ccdp/experts/key_encoder.py),
# scaled so that δ_z = 1 is the demonstrations' near / far boundary. No task code. The code also spreads the
# chunks of one primitive (how it approaches the object), so that boundary calls too many of them apart:
# δ_z = 8 was chosen on 100 val scenarios (1: 80, 4: 93, 8: 96; other encoder settings: docs/results/history.md).
extends: ccdp.yaml
method: ccdp_learned
experts: {recovery: {data: {feature: learned, delta_z: 8.0}}}
failures: {feature: learned, delta_z: 8.0}
quick:   # its own sampling side, from `ccdp tune` on training seed 0's learned run, 40 trials on 200 val scenarios
         # (0.94 -> 1.00); checked on seeds 1 and 2's val: 99 / 97 against 97 / 97 (docs/results/history.md)
  graph:
    terms:
      - {expert: state, weight: 0.287}
      - {expert: recovery, weight: {value: 0.0, after_failure: 1.93}}
  failures: {delta_z: 8.6}
  candidates: {count: 8}
  sampler: {steps: 32}
