# DP at CCDP's compute (ccdp.yaml's candidates section): DP's policy with CCDP's failure memory and 8 candidate
# pours at every step, the most likely under the policy (which, like CCDP's history expert, sees the last pour)
# kept, and no composition.
extends: dp.yaml
method: dp_candidates
failures: {feature: final_state, delta_z: 0.3, max_failures: 8}
candidates: {count: 8, reject: false, keep: likely, expert: graph, when: always}
