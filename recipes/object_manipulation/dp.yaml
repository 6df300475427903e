# DP on object_manipulation (paper §V-C): one diffusion policy on [observation, history]; failures are
# ignored. The demonstrations use one-arm / two-arm / push 70 / 20 / 10 % (the cheapest primitive that
# lifts the demonstrated mass), so DP samples one-arm most of the time whatever failed before. Budget 3
# attempts; test masses light / medium / heavy 0.10 / 0.15 / 0.75 (ccdp/tasks/object_manipulation/__init__.py).
extends: _base.yaml
method: dp
experts:
  policy: {type: mlp, conditions: [observation, history], hidden: [256, 512, 1024]}
graph: policy
quick:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
  experts:
    policy: {activation: silu}
