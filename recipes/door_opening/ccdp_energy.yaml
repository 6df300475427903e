# CCDP with energy-parameterized experts (ccdp/experts/energy.py): ε_i = ∇_a E_i, so the composed ε is the
# gradient of Σ γ_i E_i and the composition is a product of densities at every step. Otherwise ccdp_paper.yaml.
extends: ccdp_paper.yaml
method: ccdp_energy
experts:
  prior: {parameterization: energy}
  state: {parameterization: energy}
  history: {parameterization: energy}
  recovery: {hidden: [256, 512, 1024], parameterization: energy}   # hidden as ccdp_paper's: keeps the key order
