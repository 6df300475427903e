# expect: quick.train.epochs
# the door-opening recipes used to say `quick: train: {epochs: 50}` over `train: {steps: 1500}`: no effect
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation], hidden: [8]}
graph: policy
train: {steps: 1500, batch_size: 256}
quick:
  train: {epochs: 50}
