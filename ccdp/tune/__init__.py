"""``ccdp tune``: search a trained run's sampling side (weights, δ_z, candidates, sampler) on the val split with
Optuna. :mod:`ccdp.tune.space` is the search space, :mod:`ccdp.tune.study` the study, :mod:`ccdp.tune.delta` the
tuned recipe it writes."""

from ccdp.tune.space import Param, default_space, parse_space, read_space_file

__all__ = ["Param", "default_space", "parse_space", "read_space_file"]
