# DP at CCDP's compute (ccdp.yaml's candidates section): DP's policy with candidate presses — after a failure
# 8 per scene (quick: 4), those within δ_z of a failed press dropped, the most likely under the policy kept — and
# no composition. What the composition adds beyond K samples and the filter.
extends: dp.yaml
method: dp_candidates
candidates: {count: 8, keep: likely, expert: graph}
quick:
  candidates: {count: 4}
