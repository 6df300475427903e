# Default CCDP recipe, chosen on the val split (docs/results/history.md): ccdp_set.yaml — the composition of the paper with
# ONE set-conditioned recovery term ε_recovery(a | {z_1 … z_N}) instead of one term per failure — plus
# candidate chunks (ccdp/policy/candidates.py): after a failure, 16 chunks per scene, those whose classified
# primitive failed already dropped, the one the composed graph finds most likely kept. The paper's plain
# composition is ccdp_paper.yaml.
extends: ccdp_set.yaml
method: ccdp
candidates: {count: 16, keep: likely, expert: graph}
