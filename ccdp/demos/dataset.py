"""Demonstration datasets: recorded from a task's scripted demonstrator, stored as a memmapped TensorDict.

A dataset is a directory holding ``meta.json`` and a memmapped TensorDict with
one row per decision (one predicted chunk) of a successful demonstration:

- ``observation`` [M, d_x], ``history`` [M, H·(d_a + d_x)] (when H > 0);
- ``action_chunk`` [M, L, d_a] (env units): the chunk the demonstrator predicted;
- ``mode`` [M]: the demonstrator's mode label (goal, mechanism, ...);
- ``final_state`` [M, d_f]: the state the attempt reached;
- ``episode`` [M]: which demonstration the row belongs to;
- ``scenario`` (nested) [M, ...]: the hidden parameters of the row's episode
  (button position, mechanism, blocked goals, ...; ``TaskEnv.scenario_record``).

Demonstrations come from the ``demo`` scenario stream (``ccdp.tasks.base.SPLITS``):
episode *e* of a dataset with seed *s* is scenario (task, demo, s, e), so the
validation and test scenarios that evaluation draws are other streams, and the
dataset does not depend on the recording batch size.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import zlib
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from ccdp.config.plan import DemoRequest
from ccdp import keys
from ccdp.errors import DataError
from ccdp.tasks import ScriptedDemonstrator, make_env, task_class

EPISODE = "episode"
META = "meta.json"
FORMAT_VERSION = 2  # 2: scenario streams per split, the `scenario` key


def record_requested(request: DemoRequest, *, seed: int | None = None,
                     progress: bool = True) -> tuple[TensorDict, dict]:
    """The demonstrations a recipe asks for (its plan's ``demos``), under ``seed`` (default: the recipe's)."""
    return record_demos(request.task, request.episodes, request.seed if seed is None else int(seed),
                        history=request.history, predict=request.predict, execute=request.execute,
                        progress=progress)


def record_demos(task: str, episodes: int, seed: int = 0, *, history: int | None = None,
                 predict: int | None = None, execute: int | None = None, batch_size: int = 64,
                 progress: bool = True, first_episode: int = 0) -> tuple[TensorDict, dict]:
    """Roll the scripted demonstrator through the task's env; keep the decisions of successful episodes.

    ``first_episode``: where in the ``demo`` scenario stream to start; ``meta["next_episode"]`` is where the
    recording stopped (held-out demonstrations start there, ``ccdp.train.data.record_heldout``)."""
    cls = task_class(task)
    H = cls.default_history if history is None else history
    L = cls.default_predict if predict is None else predict
    p = cls.default_execute if execute is None else execute
    rows: list[TensorDict] = []
    kept = dropped = 0
    bar = tqdm(total=episodes, desc=f"demos {task}", unit="ep", disable=None if progress else True)
    cursor = first_episode
    while kept < episodes:
        B = min(batch_size, episodes - kept)
        env = make_env(task, batch_size=B, seed=seed, split="demo", first_episode=cursor,
                       history=H, predict=L, execute=p, **cls.demo_args)
        cursor += B
        demo = ScriptedDemonstrator(env)
        td = env.reset()
        scenario = TensorDict({k: torch.as_tensor(np.stack(v), dtype=torch.float32) for k, v in
                               _stack_records([env.scenario_record(s) for s in env.scenarios]).items()},
                              batch_size=[B])
        alive = torch.ones(B, dtype=torch.bool)
        steps: list[TensorDict] = []
        success = torch.zeros(B, dtype=torch.bool)
        for _ in range(env.max_attempts * 8):
            td = demo(td)
            out = env.step(td)
            nxt = out["next"]
            record = TensorDict({
                keys.OBSERVATION: td[keys.OBSERVATION],
                keys.ACTION_CHUNK: td[keys.ACTION_CHUNK],
                keys.MODE: td[keys.MODE],
                keys.FINAL_STATE: nxt[keys.FINAL_STATE],
                "alive": alive.clone(),
                EPISODE: torch.arange(B) + kept,
                keys.SCENARIO: scenario,
            }, batch_size=[B])
            if H:
                record[keys.HISTORY] = td[keys.HISTORY]
            steps.append(record)
            success |= nxt[keys.SUCCESS].reshape(B) & alive
            alive &= ~nxt["done"].reshape(B)
            if not alive.any():
                break
            td = nxt.clone()
        batch = torch.stack(steps, dim=1).reshape(-1)  # [B * T], episode-major
        good = success[batch[EPISODE] - kept]
        batch = batch[batch["alive"] & good]
        del batch["alive"]
        # renumber episodes densely
        ok_eps = torch.unique(batch[EPISODE])
        batch[EPISODE] = torch.searchsorted(ok_eps, batch[EPISODE]) + kept
        rows.append(batch)
        kept += len(ok_eps)
        dropped += B - len(ok_eps)
        bar.update(len(ok_eps))
    bar.close()
    data = torch.cat(rows)
    meta = {"format": FORMAT_VERSION, "task": task, "episodes": episodes, "seed": seed, "split": "demo",
            "first_episode": first_episode, "next_episode": cursor,
            "horizon": {"history": H, "predict": L, "execute": p}, "rows": data.batch_size[0],
            "dropped_unsuccessful": dropped, "action_dim": cls.action_dim, "obs_dim": cls.obs_dim}
    return data, meta


def _stack_records(records: list[dict]) -> dict[str, list]:
    return {k: [r[k] for r in records] for k in records[0]}


def is_dataset(path: str | Path) -> bool:
    """Whether ``path`` is a dataset folder ccdp wrote (``meta.json`` and ``data/``, nothing else visible)."""
    path = Path(path)
    return (path.is_dir() and (path / META).is_file()
            and {p.name for p in path.iterdir() if not p.name.startswith(".")} <= {META, "data"})


def save_demos(data: TensorDict, meta: dict, out: str | Path) -> Path:
    """Write the dataset to ``out`` atomically (a temporary directory, then a rename)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        data.memmap(tmp / "data")
        meta = {**meta, "checksums": checksums(data)}
        (tmp / META).write_text(json.dumps(meta, indent=2))
        if out.exists():
            backup = out.with_name(out.name + ".old")
            shutil.rmtree(backup, ignore_errors=True)
            os.replace(out, backup)
            os.replace(tmp, out)
            shutil.rmtree(backup, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def load_demos(path: str | Path, horizon: dict | None = None, task: str | None = None) -> tuple[TensorDict, dict]:
    """Load and validate a dataset; ``horizon``/``task`` (when given) must match what it was recorded with."""
    path = Path(path)
    if not (path / META).is_file():
        raise DataError(f"{path}: not a demonstration dataset (no {META}); record one with `ccdp demos`")
    try:
        meta = json.loads((path / META).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise DataError(f"{path / META}: unreadable metadata ({err})") from None
    if meta.get("format") != FORMAT_VERSION:
        raise DataError(f"{path / META}: format {meta.get('format')!r}, expected {FORMAT_VERSION}")
    if task is not None and meta.get("task") != task:
        raise DataError(f"{path}: recorded for task '{meta.get('task')}', the recipe is for '{task}'")
    if horizon is not None:
        for k in ("history", "predict", "execute"):
            if meta["horizon"].get(k) != horizon[k]:
                raise DataError(f"{path}: recorded with horizon.{k}={meta['horizon'].get(k)}, "
                                f"the recipe asks for {horizon[k]}")
    try:
        data = TensorDict.load_memmap(path / "data").to_tensordict()
    except Exception as err:  # noqa: BLE001  (any failure to read the files means a corrupt dataset)
        raise DataError(f"{path}: corrupt or truncated dataset ({type(err).__name__}: {err})") from None
    _validate(path, data, meta)
    return data, meta


def checksums(data: TensorDict) -> dict[str, int]:
    """crc32 of every tensor's bytes: a truncated or overwritten memmap file does not load silently."""
    names = sorted(data.keys(include_nested=True, leaves_only=True), key=str)
    return {_key_name(key): zlib.crc32(data[key].contiguous().numpy().tobytes()) for key in names}


def _key_name(key) -> str:
    return key if isinstance(key, str) else ".".join(key)


def _validate(path: Path, data: TensorDict, meta: dict) -> None:
    M, H, L = meta["rows"], meta["horizon"]["history"], meta["horizon"]["predict"]
    d_a, d_x = meta["action_dim"], meta["obs_dim"]
    expected = {keys.OBSERVATION: (M, d_x), keys.ACTION_CHUNK: (M, L, d_a), keys.MODE: (M,), EPISODE: (M,)}
    if H:
        expected[keys.HISTORY] = (M, H * (d_a + d_x))
    for key, shape in expected.items():
        if key not in data.keys():
            raise DataError(f"{path}: missing '{key}'")
        if tuple(data[key].shape) != shape:
            raise DataError(f"{path}: '{key}' has shape {tuple(data[key].shape)}, expected {shape}")
    actual = checksums(data)
    for key, expected_crc in meta.get("checksums", {}).items():
        if actual.get(key) != expected_crc:
            raise DataError(f"{path}: corrupt or truncated dataset ('{key}' does not match its checksum)")
    for key in (keys.OBSERVATION, keys.ACTION_CHUNK):
        if not torch.isfinite(data[key]).all():
            raise DataError(f"{path}: '{key}' holds non-finite values")
