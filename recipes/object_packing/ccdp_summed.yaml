# The former default CCDP recipe (up to 2026-12-21): the paper's composition, one recovery term per recorded
# failure, summed (eq. 5; ccdp_paper.yaml), plus candidate chunks: 16 chunks per scene at every placement, the
# one the composed graph finds most likely kept (the likelihood drops the chunks that release between two
# baskets). With two baskets full the summed terms put releases back into a full one (docs/results/history.md). ccdp.yaml
# replaces the sum by a set-conditioned recovery expert.
extends: ccdp_paper.yaml
method: ccdp_summed
candidates: {count: 16, reject: false, keep: likely, expert: graph, when: always}
quick:
  candidates: null   # quick experts interpolate too much for it to help, at ~8x the evaluation
