# DP at CCDP's compute (ccdp.yaml's candidates section): DP's policy, with CCDP's failure memory and candidate
# chunks — after a failure 8 chunks per scene, those within δ_z of a recorded failure dropped, the most likely
# under the policy kept — and no composition. What the composition adds beyond K samples and the filter.
extends: dp.yaml
method: dp_candidates
failures: {feature: action, delta_z: 0.3, max_failures: 8}
candidates: {count: 8, keep: likely, expert: graph}
