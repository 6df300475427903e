"""The reproduction's expert cache: methods that differ only in what the trained networks never read share
their networks (one training for both), and a network whose training reads the key feature does not."""

from pathlib import Path

from ccdp.config.load import load_recipe
from ccdp.demos.dataset import record_demos
from ccdp.reproduce.cache import ExpertCache

RECIPES = Path(__file__).resolve().parents[1] / "recipes" / "object_manipulation"


def keys(method, demos, *overrides):
    return ExpertCache.keys(load_recipe(RECIPES / f"{method}.yaml", overrides, quick=True), demos)


def test_a_policy_trained_on_demonstrations_is_shared_across_failure_features():
    demos, _ = record_demos("object_manipulation", 6, seed=0, history=2, predict=8, execute=8)
    # dp_candidates adds the failure memory (primitive key feature) and candidates: the policy is DP's
    assert keys("dp", demos) == keys("dp_candidates", demos)
    assert keys("dp_star", demos) == keys("dp_star_candidates", demos)
    # the recovery expert is conditioned on the key feature, so another feature is another network;
    # the prior and state experts, trained on the demonstrations alone, stay the same
    ccdp, other = keys("ccdp", demos), keys("ccdp", demos, "failures.feature=action",
                                            "experts.recovery.data.feature=action")
    assert ccdp["recovery"] != other["recovery"]
    assert (ccdp["prior"], ccdp["state"]) == (other["prior"], other["state"])
