# CCDP (ccdp.yaml) with a key feature learned from the demonstrations instead of the hand-given one (the action):
# z = E(chunk), the code of a chunk autoencoder whose decoder also sees the state (ccdp/experts/key_encoder.py),
# scaled so that δ_z = 1 is the demonstrations' near / far boundary. No task code. The demonstrations press
# one button anywhere in a continuous range, so that boundary says little about when two presses are one:
# δ_z = 0.25 was chosen on 100 val scenarios (0.1: 80, 0.25: 88, 0.5: 87, 1.0: 71; docs/results/history.md).
extends: ccdp.yaml
method: ccdp_learned
experts: {recovery: {data: {feature: learned, delta_z: 0.25}}}
failures: {feature: learned, delta_z: 0.25}
