# DP* at CCDP's compute: after a failure the selector picks a bin that has not failed, and the policy draws
# 8 presses in it (quick: 4, ccdp.yaml's K), the most likely under the policy kept. Its memory holds bins, which
# no press alone tells, so nothing is rejected.
extends: dp_star.yaml
method: dp_star_candidates
candidates: {count: 8, reject: false, keep: likely, expert: graph}
quick:
  candidates: {count: 4}
