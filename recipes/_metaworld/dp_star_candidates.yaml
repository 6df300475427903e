# DP* at CCDP's compute: the selector picks a cell that has not failed, the policy draws 8 chunks in it, the most
# likely kept (its memory holds regions, which no chunk alone tells, so nothing is rejected).
method: dp_star_candidates
candidates: {count: 8, reject: false, keep: likely, expert: graph}
