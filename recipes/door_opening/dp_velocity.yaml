# DP with a flow-matching policy (ccdp/experts/velocity.py): dp.yaml's network trained on the straight path's
# velocity instead of ε. Otherwise dp.yaml.
extends: dp.yaml
method: dp_velocity
experts:
  policy: {parameterization: velocity}
