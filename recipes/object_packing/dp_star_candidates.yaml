# DP* at CCDP's compute: at every placement the policy draws 16 chunks in the basket the selector picked
# (ccdp.yaml's K), the most likely under the policy kept. At quick size CCDP draws one chunk, so there is no
# compute-matched row to add (ccdp reproduce leaves this method out there).
extends: dp_star.yaml
method: dp_star_candidates
candidates: {count: 16, reject: false, keep: likely, expert: graph, when: always}
quick:
  candidates: null
