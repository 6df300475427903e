# dp.yaml with the paper's sampler, 100-step DDPM, instead of the shipped DPM-Solver++(2M) at 16 steps (chosen on
# the val split: docs/results/history.md, 2026-12-24 third session).
extends: dp.yaml
method: dp_ddpm
sampler: {type: ddpm}   # another type: replaces the base's sampler
