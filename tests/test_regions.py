"""DP*'s regions: grid labels of the demonstrations and the selector that skips failed regions."""

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.policy.regions import RegionSelector, num_regions, region_index, region_labels


def test_grid_index_is_row_major_and_clamped():
    chunks = torch.tensor([[[-0.5, -0.5]], [[0.49, -0.5]], [[-0.5, 0.49]], [[0.5, 0.5]], [[9.0, -9.0]]])
    index = region_index(chunks, [2, 3], (-0.5, -0.5), (0.5, 0.5))
    assert index.tolist() == [0, 3, 2, 5, 3]


def test_labels_from_modes_or_grid():
    data = TensorDict({keys.MODE: torch.tensor([2, 0]), keys.ACTION_CHUNK: torch.tensor([[[0.9, 0.9]], [[-0.9, 0.9]]])},
                      batch_size=[2])
    assert region_labels(data, {"regions": "labels"}, 4, (-1, -1), (1, 1)).argmax(-1).tolist() == [2, 0]
    grid = region_labels(data, {"regions": "grid", "bins": [2, 2]}, 0, (-1, -1), (1, 1))
    assert grid.shape == (2, 4) and grid.argmax(-1).tolist() == [3, 1]
    assert num_regions({"regions": "grid", "bins": [4, 5]}, 0) == 20


def _memory(failed_regions, R=4, N=3):
    B = len(failed_regions)
    features, mask = torch.zeros(B, N, R), torch.zeros(B, N, dtype=torch.bool)
    for b, regions in enumerate(failed_regions):
        for i, r in enumerate(regions):
            features[b, i, r], mask[b, i] = 1.0, True
    return TensorDict({keys.FAILURES: {"features": features, "mask": mask}}, batch_size=[B])


def test_selector_never_picks_a_failed_region_until_all_failed():
    selector = RegionSelector(4)
    td = _memory([[0, 1]] * 500 + [[0, 1, 2]] * 500)
    picks = selector(td, generator=torch.Generator().manual_seed(0)).argmax(-1)
    assert set(picks[:500].tolist()) == {2, 3}
    assert set(picks[500:].tolist()) == {3}
    # uniform among the open ones (the paper's random region selection)
    assert abs((picks[:500] == 2).float().mean().item() - 0.5) < 0.08
    everything_failed = _memory([[0, 1, 2]] * 200, N=4)
    everything_failed[keys.FAILURE_FEATURES][:, 3, 3] = 1.0
    everything_failed[keys.FAILURE_MASK][:, 3] = True
    assert len(set(selector(everything_failed).argmax(-1).tolist())) > 1  # starts over


def test_frequency_mode_follows_the_demonstrations():
    selector = RegionSelector(3, frequencies=torch.tensor([8.0, 1.0, 1.0]), mode="frequency")
    picks = selector(_memory([[]] * 2000, R=3), generator=torch.Generator().manual_seed(1)).argmax(-1)
    assert abs((picks == 0).float().mean().item() - 0.8) < 0.05


def test_training_records_region_shares_that_frequency_mode_needs(tmp_path):
    from pathlib import Path

    import pytest

    from ccdp.demos.dataset import record_demos
    from ccdp.errors import CheckpointError
    from ccdp.runs.loading import TrainedRun
    from ccdp.policy.assembly import _region_frequencies
    from ccdp.config.load import load_recipe
    from ccdp.train.data import demo_rows
    from ccdp.runs.directory import save_region_frequencies
    from ccdp.runs.normalizers import Normalizers

    recipe_path = Path(__file__).resolve().parents[1] / "recipes" / "reach2d" / "dp_star.yaml"
    recipe = load_recipe(recipe_path, overrides=["selector.mode=frequency"])
    demos, _ = record_demos("reach2d", 200, seed=0, progress=False)
    run = TrainedRun(tmp_path, recipe, {}, None)
    with pytest.raises(CheckpointError, match="regions.json: missing"):
        _region_frequencies(run)
    rows = demo_rows(recipe, demos, Normalizers.fit(demos, "action", ((-1, -1), (1, 1))))
    save_region_frequencies(tmp_path, rows[keys.REGION])
    shares = torch.bincount(demos[keys.MODE].long(), minlength=4).float() / demos.batch_size[0]
    assert torch.allclose(_region_frequencies(run), shares)
    assert shares[0] > shares[3]  # the skewed goal frequencies of reach2d
