# CCDP with energy-parameterized experts (ccdp/experts/energy.py): ε_i = ∇_a E_i, so the composed ε is the
# gradient of Σ γ_i E_i and the composition is a product of densities at every step. Otherwise ccdp_paper.yaml,
# trained 3000 steps (quick 2000).
extends: ccdp_paper.yaml
method: ccdp_energy
experts:
  prior: {parameterization: energy}
  state: {parameterization: energy}
  recovery: {hidden: [128, 128, 128], parameterization: energy}   # hidden as ccdp_paper's: keeps the key order
train: {steps: 3000}
quick:
  demos: {}   # merges nothing: places train after demos in the quick section
  train: {steps: 2000}
