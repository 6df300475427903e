"""The expert cache of a reproduction: a network that two methods train identically is trained once."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

from ccdp.reproduce.jobs import Job
from ccdp.util.files import atomic_write


# ------------------------------------------------------------------ shared experts
class ExpertCache:
    """Content-addressed expert checkpoints of one reproduction: the key of a network is the hash of its
    training record and of the keys of the networks its training depends on (recovery synthesis, residual
    base), so two runs whose network would be trained identically share one training."""

    def __init__(self):
        self.index: dict[str, Path] = {}

    @staticmethod
    def keys(recipe, demos) -> dict[str, str]:
        from ccdp.train.plan import training_records

        return network_hashes(recipe.plan, training_records(recipe.plan, demos))

    def register(self, job: Job, keys: dict[str, str]) -> None:
        from ccdp.runs.directory import expert_path

        for name, key in keys.items():
            if expert_path(job.run, name).is_file():
                self.index.setdefault(key, expert_path(job.run, name))

    def lend(self, job: Job, keys: dict[str, str]) -> list[str]:
        """Copy every already-trained network the job's recipe would train identically into its run."""
        from ccdp.runs.directory import expert_path

        lent = []
        for name, key in keys.items():
            donor, target = self.index.get(key), expert_path(job.run, name)
            if donor is None or target.exists() or donor == target:
                continue
            _copy_atomic(donor, target)
            stats = donor.parent.parent / "recovery" / f"{donor.stem}.json"  # its recovery data's statistics
            if stats.is_file():
                _copy_atomic(stats, job.run / "recovery" / f"{name}.json")
            lent.append(f"'{name}' from {donor.parent.parent.relative_to(donor.parents[4]).as_posix()}")
        return lent


def network_hashes(plan, records: dict[str, object]) -> dict[str, str]:
    """Each network of ``plan`` -> the hash of ``records[network]`` and of its dependencies' hashes."""
    hashes: dict[str, str] = {}

    def key(name: str) -> str:
        if name not in hashes:
            deps = [key(d) for d in sorted(plan.networks[name].dependencies)]
            payload = json.dumps({"record": records[name], "depends": deps}, sort_keys=True, default=str)
            hashes[name] = hashlib.sha256(payload.encode()).hexdigest()
        return hashes[name]

    return {name: key(name) for name in records}


def _copy_atomic(source: Path, target: Path) -> None:
    atomic_write(target, lambda tmp: shutil.copyfile(source, tmp))
