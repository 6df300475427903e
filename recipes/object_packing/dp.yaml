# DP on object_packing (paper §V-D): one diffusion policy on the observation (gripper and current cube);
# failures are ignored. The demonstrations prefer nearer baskets only by frequency (0.6 / 0.3 / 0.1), and
# the fills are not observed, so DP keeps returning to full baskets: with the budget of 20 attempts a
# picker with those frequencies succeeds with probability 0.108 (ccdp/tasks/object_packing.py).
task: object_packing
method: dp
seed: 0
horizon: {history: 0, predict: 8, execute: 8}        # H, L, p (Table I)
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
graph: policy
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 4000, batch_size: 1024, lr: 3.0e-3}   # 1000 x 256: 23 % of DP's releases between baskets, 4000 x 1024: 0 % (README)
eval: {episodes: 100, max_attempts: 20, batch_size: 100}
quick:
  demos: {episodes: 150}
  train: {steps: 1000, batch_size: 256}   # the former budget, for the quick reproduction's 15 min (README)
