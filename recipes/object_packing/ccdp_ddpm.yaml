# ccdp.yaml with the paper's sampler, 100-step DDPM, instead of the shipped DPM-Solver++(2M) at 16 steps (chosen on
# the val split: docs/results/history.md, 2026-12-24 third session).
extends: ccdp.yaml
method: ccdp_ddpm
sampler: {type: ddpm}   # another type: replaces the base's sampler
quick:
  sampler: {type: ddpm}   # over the quick section's DPM-Solver++ at 8 steps too
