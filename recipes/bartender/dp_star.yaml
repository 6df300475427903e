# DP* on bartender: the policy is also conditioned on the cup the demonstrator filled (its distance rank,
# the region); the selector picks, uniformly, a cup that is not in the memory (the memory records fills).
# No history condition: in the demonstrations the region is always the cup after the one the history shows,
# so at test time (the selector picks any open cup) the two conditions would contradict each other.
extends: _base.yaml
method: dp_star
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [256, 512, 1024]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
quick:
  demos: {}   # merges nothing: places experts after demos in the quick section; SiLU, as every quick expert
  experts: {policy: {hidden: [256, 256, 256], activation: silu}}
