# DP at CCDP's compute (ccdp.yaml's candidates section): DP's policy with CCDP's failure memory and 16 candidate
# chunks at every placement, the most likely under the policy kept, and no composition. Left out at quick size (ccdp
# reproduce skips a method whose quick recipe has no candidates) to hold the first command's time; the table's
# ε̂-per-attempt column says what each method spent.
extends: dp.yaml
method: dp_candidates
failures: {feature: final_state, delta_z: 0.3, max_failures: 8}
candidates: {count: 16, reject: false, keep: likely, expert: graph, when: always}
quick:
  candidates: null
