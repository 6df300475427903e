# The former default CCDP recipe (up to 2026-12-21; ccdp.yaml replaces the sum by a set-conditioned recovery
# expert): the paper's composition, ccdp_paper.yaml, plus candidate chunks (ccdp/policy/candidates.py): after a
# failure, 8 presses per scene, those within δ_z of a failed press dropped, the one the composed graph finds
# most likely kept.
extends: ccdp_paper.yaml
method: ccdp_summed
candidates: {count: 8, keep: likely, expert: graph}
quick:
  candidates: {count: 4}   # half the evaluation time of 8
  demos: {}                # merges nothing: keeps candidates first in the quick section
