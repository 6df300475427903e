# DP on door_opening (paper §V-A): one diffusion policy on [observation, history]; failures are ignored.
# Every demonstration opens the door on its first attempt, from the same pose, so the policy learns the
# four-mechanism mixture and samples one of them at random at every attempt.
extends: _base.yaml
method: dp
experts:
  policy: {type: mlp, conditions: [observation, history], hidden: [256, 512, 1024]}
graph: policy
quick:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
  experts:
    policy: {activation: silu}
