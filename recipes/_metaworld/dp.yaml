# DP on a Meta-World task: one diffusion policy on the observation (the goal zeroed, as ML1 does). It samples
# the demonstrated goals and ignores its failures.
method: dp
experts:
  policy: {type: mlp, conditions: [observation], hidden: [256, 256, 256]}
graph: policy
failures: {feature: final_state, delta_z: 0.3, max_failures: 22}   # recorded only to measure repeat_failure_rate
