# DP at CCDP's compute (ccdp.yaml's candidates section): DP's policy with CCDP's failure memory and candidate
# chunks — after a failure 16 chunks per scene, those whose classified primitive failed already dropped, the most
# likely under the policy kept — and no composition. What the composition adds beyond K samples and the filter.
extends: dp.yaml
method: dp_candidates
failures: {feature: primitive, delta_z: 0.5, max_failures: 4}
candidates: {count: 16, keep: likely, expert: graph}
