"""Contracts of the composer: ``reduce: mean`` counts only the members that contributed."""

import torch
from tensordict import TensorDict
from torch import nn

from ccdp import keys
from ccdp.composers import compose
from ccdp.experts import Expert

L, D = 1, 2


class Const(nn.Module):
    """ε = 0 for the prior; for the recovery expert ε = z itself (or NaN where z[0] is NaN)."""

    def __init__(self, use_condition: bool):
        super().__init__()
        self.use_condition = use_condition

    def forward(self, noisy, t, *conditions):
        if not self.use_condition:
            return torch.zeros_like(noisy)
        return conditions[0].reshape(noisy.shape)


def experts():
    return {"prior": Expert(Const(False), []), "recovery": Expert(Const(True), ["failure"])}


def eps(graph, features, mask):
    td = TensorDict({keys.NOISY_ACTION: torch.zeros(features.shape[0], L, D),
                     keys.TIMESTEP: torch.zeros(features.shape[0], dtype=torch.long),
                     "failures": {"features": features, "mask": mask}}, batch_size=[features.shape[0]])
    return compose(graph, experts()).eps_from(td)


MEAN = {"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures", "reduce": "mean"}]}


def test_mean_divides_by_unmasked_members_only():
    features = torch.tensor([[[1.0, 1.0], [5.0, 5.0], [3.0, 3.0]]])
    out = eps(MEAN, features, torch.tensor([[True, False, True]]))
    torch.testing.assert_close(out, torch.full((1, L, D), 2.0))  # (1 + 3) / 2, not / 3


def test_mean_does_not_count_a_guarded_non_finite_member():
    features = torch.tensor([[[1.0, 1.0], [float("nan"), 0.0], [3.0, 3.0]], [[4.0, 4.0], [0.0, 0.0], [0.0, 0.0]]])
    mask = torch.tensor([[True, True, True], [True, False, False]])
    out = eps(MEAN, features, mask)
    torch.testing.assert_close(out[0], torch.full((L, D), 2.0))  # the NaN member fell back to the base: 4 / 2
    torch.testing.assert_close(out[1], torch.full((L, D), 4.0))
    summed = eps({"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures"}]}, features, mask)
    torch.testing.assert_close(summed[0], torch.full((L, D), 4.0))
