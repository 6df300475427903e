# Default CCDP recipe, chosen on the val split (docs/results/history.md): ccdp_set.yaml — a set-conditioned
# recovery expert ε_recovery(a | {z_1 … z_N}) in one composed term, instead of the paper's one term per failure
# summed (ccdp_summed.yaml, the former default): with two baskets full the summed terms put releases back into
# a full one, the set expert has seen such sets. Plus candidate chunks: 16 chunks per scene at every placement,
# the one the composed graph finds most likely kept (the likelihood drops the chunks that release between two
# baskets). The paper's plain composition is ccdp_paper.yaml.
# Key feature z = the final state, (x, y) where the cube came to rest (the height is left out: inside a
# basket it only says how full the basket was; ccdp/tasks/object_packing/__init__.py). A failure is a cube
# left on a full basket's stack or on the table; the memory lasts the whole episode (all twelve placements).
extends: ccdp_set.yaml
method: ccdp
candidates: {count: 16, reject: false, keep: likely, expert: graph, when: always}
quick:   # `ccdp tune` on training seed 1's quick run, 15 trials: val 0.54 -> 0.98 (50 scenarios); checked on seeds 0
         # and 2's val: 99 / 95 against 98 / 82 (docs/results/history.md). At quick size the state
         # expert at full weight carries its interpolation into every chunk; 16 candidates at 8 steps cost about
         # as much as 8 at 16.
  graph:
    terms:
      - {expert: state, weight: 0.463}
      - {expert: recovery, weight: {value: 0.0, after_failure: 0.973}}
  candidates: {count: 16}
  sampler: {type: dpm_solver, steps: 8}
