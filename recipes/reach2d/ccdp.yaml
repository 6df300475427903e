# Default CCDP recipe, chosen on the val split (docs/results/history.md): the composition of the paper with ONE set-conditioned
# recovery term ε_recovery(a | {z_1 … z_N}) (ccdp/experts/set_recovery.py) instead of one term per failure:
# ccdp_set.yaml under the method name ccdp. The paper's plain composition is ccdp_paper.yaml.
extends: ccdp_set.yaml
method: ccdp
