# CCDP (ccdp.yaml) with a key feature learned from the demonstrations instead of the hand-given one (the final
# state, where the hand ended): z = E(chunk), the code of a chunk autoencoder whose decoder also sees the state
# (ccdp/experts/key_encoder.py), scaled so that δ_z = 1 is the demonstrations' near / far boundary. No task code.
extends: ccdp.yaml
method: ccdp_learned
experts: {recovery: {data: {feature: learned, delta_z: 1.0}}}
failures: {feature: learned, delta_z: 1.0}
