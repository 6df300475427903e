# Default CCDP recipe, chosen on the val split (docs/results/history.md): ccdp_set.yaml — the composition of the paper with
# ONE set-conditioned recovery term ε_recovery(a | {z_1 … z_N}) instead of one term per failure — plus
# candidate chunks (ccdp/policy/candidates.py): after a failure, 8 chunks per scene, those within δ_z of a recorded
# failure dropped, the one the composed graph finds most likely kept. The paper's plain composition is
# ccdp_paper.yaml.
extends: ccdp_set.yaml
method: ccdp
candidates: {count: 8, keep: likely, expert: graph}
quick:
  demos: {}   # merges nothing: places experts after demos in the quick section
  experts: {recovery: {train: {steps: 1000}}}   # val +3 [−1, +7] against 2 000 (docs/results/history.md)
