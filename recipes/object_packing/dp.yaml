# DP on object_packing (paper §V-D): one diffusion policy on the observation (gripper and current cube);
# failures are ignored. The demonstrations prefer nearer baskets only by frequency (0.6 / 0.3 / 0.1), and
# the fills are not observed, so DP keeps returning to full baskets.
extends: _base.yaml
method: dp
# Its expert is named and specified as CCDP's state expert, so a reproduction that runs both trains it once.
experts:
  state: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
graph: state
quick:   # 1 000 steps of batch 256: a small temporal UNet, since an MLP trained so briefly releases between baskets;
         # SiLU, as every quick expert (docs/results/history.md)
  experts: {state: {type: unet, conditions: [observation], down_dims: [32, 64], kernel_size: 3, activation: silu}}
