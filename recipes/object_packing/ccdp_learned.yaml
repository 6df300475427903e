# CCDP (ccdp.yaml) with a key feature learned from the demonstrations instead of the hand-given one (the final
# state, where the cube came to rest): z = E(chunk), the code of a chunk autoencoder whose decoder also sees the
# state (ccdp/experts/key_encoder.py), scaled so that δ_z = 1 is the demonstrations' near / far boundary. No task
# code.
extends: ccdp.yaml
method: ccdp_learned
experts: {recovery: {data: {feature: learned, delta_z: 1.0}}}
failures: {feature: learned, delta_z: 1.0}
quick:
  experts: {recovery: {data: {feature: learned, delta_z: 1.0}}}
  # its own sampling side, from `ccdp tune` on training seed 2's learned run (val 0.74 -> 1.00): the one ccdp.yaml
  # tuned with the hand-given feature leaves that run at 40 (docs/results/history.md)
  graph:
    terms:
      - {expert: state, weight: 0.266}
      - {expert: recovery, weight: {value: 0.0, after_failure: 1.59}}
  candidates: {count: 8}
  sampler: {steps: 32}
