"""The shipped reach2d recipes at the smallest size that still trains and evaluates end to end (seconds, not a
usable policy): for tests of plumbing (devices, worker processes), not of quality."""

from pathlib import Path

import yaml

from ccdp.config.load import resolve_recipe_dict

ROOT = Path(__file__).resolve().parents[1]


def tiny_reach2d(tmp_path: Path, method: str = "dp", *, episodes: int = 5, residual: bool = False) -> Path:
    """``recipes/reach2d/METHOD.yaml`` with small networks, 150 training steps, 20 diffusion steps and
    ``episodes`` test episodes; ``residual``: the recovery expert corrects the frozen prior (``residual: prior``)."""
    cfg = resolve_recipe_dict(ROOT / "recipes" / "reach2d" / f"{method}.yaml")  # its base merged in
    cfg.pop("quick", None)
    for spec in cfg["experts"].values():
        if "hidden" in spec:
            spec["hidden"] = [32, 32]
        data = spec.get("data")
        if isinstance(data, dict) and data.get("source") == "recovery":
            data.update(states=10, actions_per_state=4)
            if residual:
                spec.update(residual="prior", zero_init=True)
    cfg["demos"] = {"episodes": 30}
    cfg["train"].update(steps=150, batch_size=128)
    cfg["diffusion"] = {"schedule": "cosine", "steps": 20}
    cfg["sampler"] = {"type": "ddpm"}
    cfg["eval"] = {"episodes": episodes, "max_attempts": 3, "batch_size": episodes}
    path = tmp_path / f"{method}.yaml"
    path.write_text(yaml.safe_dump(cfg, allow_unicode=True))
    return path
