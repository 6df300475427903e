# DP* at CCDP's compute: at every step the policy draws 8 pours into the cup the selector picked (ccdp.yaml's K),
# the most likely under the policy kept.
extends: dp_star.yaml
method: dp_star_candidates
candidates: {count: 8, reject: false, keep: likely, expert: graph, when: always}
