# Default CCDP recipe, chosen on the val split (docs/results/history.md): the paper's composition (ccdp_paper.yaml), plus
# candidate chunks (ccdp/policy/candidates.py): 8 pours per scene at every step, the one the history expert (which
# sees the last pour) finds most likely kept, and the filled cups' recovery terms averaged (reduce: mean)
# instead of summed. Both keep a leaky recovery term from sending the pour off the cups.
extends: ccdp_paper.yaml
method: ccdp
graph:
  terms:
    - {expert: state, weight: 1.0}
    - {expert: history, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0, reduce: mean}
candidates: {count: 8, reject: false, keep: likely, expert: history, when: always}
