# DP on button_pressing (paper §V-B): one diffusion policy on the state x_t (H = 0, L = p = 1).
# The observation (the finger at its rest pose) says nothing about the hidden button, so DP
# samples the demonstrated targets, uniform over the search square, and ignores its failures:
# it is a random search.
extends: _base.yaml
method: dp
# Its expert is named and specified as CCDP's state expert, so a reproduction that runs both trains it once.
experts:
  state: {type: mlp, conditions: [observation], hidden: [256, 256, 256]}
graph: state
failures: {feature: action, delta_z: 0.16, max_failures: 30}   # recorded only to measure repeat_failure_rate
quick:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
  experts:
    state: {activation: silu}
