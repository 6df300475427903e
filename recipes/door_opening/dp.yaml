# DP on door_opening (paper §V-A): one diffusion policy on [observation, history]; failures are ignored.
# Every demonstration opens the door on its first attempt, from the same pose, so the policy learns the
# four-mechanism mixture and samples one of them at random at every attempt: 1 - (3/4)^5 = 0.76.
task: door_opening
method: dp
seed: 0
horizon: {history: 2, predict: 8, execute: 8}        # H, L, p (Table I)
demos: {episodes: 400}
experts:
  policy: {type: mlp, conditions: [observation, history], hidden: [256, 512, 1024]}
graph: policy
diffusion: {schedule: cosine, steps: 100}
sampler: {type: ddpm}
train: {steps: 1500, batch_size: 256, lr: 3.0e-3}   # Table I trains 100 epochs of batch 32; we train by steps
eval: {episodes: 100, max_attempts: 5, batch_size: 100}
quick:
  demos: {episodes: 200}
  eval: {episodes: 100}
