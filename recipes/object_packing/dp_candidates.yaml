# DP at CCDP's compute (ccdp.yaml's candidates section): DP's policy with CCDP's failure memory and 16 candidate
# chunks at every placement, the most likely under the policy kept, and no composition. At quick size CCDP draws
# one chunk, so there is no compute-matched row to add (ccdp reproduce leaves this method out there).
extends: dp.yaml
method: dp_candidates
failures: {feature: final_state, delta_z: 0.3, max_failures: 8}
candidates: {count: 16, reject: false, keep: likely, expert: graph, when: always}
quick:
  candidates: null
