# Default CCDP recipe, chosen on the val split (docs/results/history.md): ccdp_set.yaml — a set-conditioned
# recovery expert ε_recovery(a | {z_1 … z_N}) in one composed term, instead of the paper's one term per failure
# summed (ccdp_summed.yaml, the former default) — plus candidate chunks: after a failure, 8 presses per scene
# (quick: 4), those within δ_z of a failed press dropped, the one the composed graph finds most likely kept.
# The recovery expert trains 4 000 steps at both sizes (1 000 or 2 000 at quick size lose 5 and 4 points on 300
# val scenarios: docs/results/history.md). Key feature z = the action (the pressed target).
extends: ccdp_set.yaml
method: ccdp
candidates: {count: 8, keep: likely, expert: graph}
quick:
  candidates: {count: 4}   # half the evaluation time of 8
  demos: {}                # merges nothing: keeps candidates first in the quick section
