# DP* at CCDP's compute: after a failure the selector picks a mechanism that has not failed, and the policy draws
# 8 chunks in it (ccdp.yaml's K), the most likely under the policy kept. Its memory holds regions, which no chunk
# alone tells, so nothing is rejected.
extends: dp_star.yaml
method: dp_star_candidates
candidates: {count: 8, reject: false, keep: likely, expert: graph}
