# CCDP with flow-matching experts (ccdp/experts/velocity.py): the prior, state and history networks learn the
# straight path's velocity and answer ε through the map of ccdp/diffusion/parameterization.py; the recovery
# expert stays an ε network (a residual expert adds its ε to the prior's). A graph that mixes the two kinds.
# Otherwise ccdp.yaml.
extends: ccdp.yaml
method: ccdp_velocity
experts:
  prior: {parameterization: velocity}
  state: {parameterization: velocity}
  history: {parameterization: velocity}
