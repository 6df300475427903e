# DP at CCDP's compute (ccdp.yaml's candidates section): DP's policy with the failure memory and candidate
# chunks, and no composition.
method: dp_candidates
candidates: {count: 8, keep: likely, expert: graph}
