# DP on bartender (paper §V-E): one diffusion policy on [observation, history]. The fills are not
# observed; only the H = 2 history shows where the last pour went, so DP often pours again into a cup it
# already filled (an overflow). The budget of 6 attempts is calibrated in ccdp/tasks/bartender.py.
task: bartender
method: dp
seed: 0
horizon: {history: 2, predict: 8, execute: 4}        # H, L, p (Table I)
demos: {episodes: 300}
experts:
  policy: {type: mlp, conditions: [observation, history], hidden: [256, 512, 1024]}
graph: policy
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}
eval: {episodes: 100, max_attempts: 6, batch_size: 100}
quick:
  demos: {episodes: 150}
  train: {steps: 1000}
