# DP* at CCDP's compute: at every placement the policy draws 16 chunks in the basket the selector picked
# (ccdp.yaml's K), the most likely under the policy kept. Left out at quick size (ccdp reproduce skips a method
# whose quick recipe has no candidates) to hold the first command's time; the table's ε̂-per-attempt column says
# what each method spent.
extends: dp_star.yaml
method: dp_star_candidates
candidates: {count: 16, reject: false, keep: likely, expert: graph, when: always}
quick:
  candidates: null
