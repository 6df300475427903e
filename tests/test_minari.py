"""Demonstrations in and out of Minari (``ccdp demos export`` / ``ccdp demos import``), as the README shows them."""

from __future__ import annotations

import json
import os

import pytest
import torch

if os.environ.get("CCDP_REQUIRE_METAWORLD") != "1":
    pytest.importorskip("minari")

from ccdp.cli.parser import main  # noqa: E402
from ccdp.demos.dataset import load_demos  # noqa: E402


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "reach2d"
    assert main(["demos", "reach2d", "--episodes", "12", "--out", str(out)]) == 0
    return out


def test_round_trip_keeps_every_field_byte_for_byte(demos, tmp_path):
    assert main(["demos", "export", str(demos), "--format", "minari", "--out", str(tmp_path / "mn")]) == 0
    assert (tmp_path / "mn" / "data" / "metadata.json").is_file()
    assert main(["demos", "import", str(tmp_path / "mn"), "--task", "reach2d", "--out", str(tmp_path / "back")]) == 0
    before, meta = load_demos(demos)
    after, meta_after = load_demos(tmp_path / "back")
    names = sorted(before.keys(include_nested=True, leaves_only=True), key=str)
    assert names == sorted(after.keys(include_nested=True, leaves_only=True), key=str)
    assert ("scenario", "goal") in names or any(isinstance(n, tuple) and n[0] == "scenario" for n in names)
    for name in names:
        assert before[name].dtype == after[name].dtype, name
        assert before[name].numpy().tobytes() == after[name].numpy().tobytes(), name
    assert meta_after["checksums"] == meta["checksums"]
    assert {k: meta_after[k] for k in ("task", "horizon", "seed", "episodes")} == \
        {k: meta[k] for k in ("task", "horizon", "seed", "episodes")}


def test_import_refuses_what_it_cannot_use(demos, tmp_path, capsys):
    assert main(["demos", "export", str(demos), "--out", str(tmp_path / "mn")]) == 0
    capsys.readouterr()
    assert main(["demos", "import", str(tmp_path / "mn"), "--task", "button_pressing", "--out",
                 str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {tmp_path / 'mn'}: ccdp_meta.task is 'reach2d', --task asks for 'button_pressing'"]
    meta = tmp_path / "mn" / "data" / "metadata.json"
    stored = json.loads(meta.read_text())
    del stored["ccdp_meta"]
    meta.write_text(json.dumps(stored))
    assert main(["demos", "import", str(tmp_path / "mn"), "--task", "reach2d", "--out", str(tmp_path / "x")]) == 2
    assert "missing 'ccdp_meta'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["demos", "import", str(demos), "--task", "reach2d", "--out", str(tmp_path / "x")]) == 2
    assert "not a Minari dataset" in capsys.readouterr().err


def test_an_imported_dataset_trains(demos, tmp_path):
    assert main(["demos", "export", str(demos), "--out", str(tmp_path / "mn")]) == 0
    assert main(["demos", "import", str(tmp_path / "mn"), "--task", "reach2d", "--out", str(tmp_path / "back")]) == 0
    data, _ = load_demos(tmp_path / "back")
    assert torch.isfinite(data["action_chunk"]).all()
    run = tmp_path / "run"
    assert main(["train", "recipes/reach2d/dp.yaml", "--demos", str(tmp_path / "back"), "--out", str(run),
                 "--set", "train.steps=5", "--set", "demos.episodes=12"]) == 0
    assert (run / "experts").is_dir()
