# DP* at CCDP's compute: after a failure the selector picks a primitive that has not failed, and the policy draws
# 16 chunks of it (ccdp.yaml's K), the most likely under the policy kept. Its memory holds regions, which a chunk
# alone does not give, so nothing is rejected.
extends: dp_star.yaml
method: dp_star_candidates
candidates: {count: 16, reject: false, keep: likely, expert: graph}
