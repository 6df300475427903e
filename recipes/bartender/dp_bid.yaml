# DP with a selector from the literature that needs no failure memory: Bidirectional Decoding's backward
# coherence (Liu et al., ICLR 2025; ccdp/policy/candidates.py). At CCDP's compute (8 chunks at every step), the one
# closest to what the previous chunk planned for the waypoints it did not execute is kept (decay 0.5). Only
# bartender's chunks overlap (L = 8 > p = 4): on the other paper tasks L = p, so it has nothing to compare.
extends: dp.yaml
method: dp_bid
candidates: {count: 8, reject: false, keep: coherent, when: always}
