"""Demonstrations in and out of the Minari format (``ccdp demos export`` / ``ccdp demos import``), through the
``minari`` library (the ``gym`` or ``metaworld`` extra).

A ccdp dataset holds one row per decision; a Minari dataset one episode per demonstration, one step per
decision. Exported, episode *e* holds, for its T decisions:

- ``observations`` [T + 1, d_x]: each decision's observation, then the last one repeated (Minari stores the
  observation after the last step, which a ccdp dataset does not record);
- ``actions`` [T, L·d_a]: the predicted chunks, flattened;
- ``infos`` [T + 1]: ``mode``, ``final_state``, ``history`` (when H > 0) and ``scenario/<name>`` of each decision
  at index t + 1 (index 0, the reset, holds zeros);
- the dataset's ``meta.json`` (task, horizon, seed) as the Minari metadata entry ``ccdp_meta``.

Imported, the rows come back in order with every tensor byte for byte (``tests/test_minari.py``). A Minari
dataset that lacks a field the task needs is refused (:class:`~ccdp.errors.DataError`, exit 2) naming it.

A dataset that Minari's own ``DataCollector`` recorded on a task's gymnasium env (one step per env step, no
``ccdp_meta``) is imported where the task says how to cut an episode of env steps into its decisions
(``decisions_from_env_steps``, e.g. the Meta-World tasks): the dataset then starts the task's ``demo`` stream
nowhere (``seed`` null), so training holds out none of it for the validation loss.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.errors import DataError

EPISODE = "episode"
NAMESPACE = "ccdp"


def _minari():
    try:
        import gymnasium
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError as err:
        raise DataError(f"Minari datasets need the gym extra (pip install -e '.[gym]'): module "
                        f"'{(err.name or str(err)).split('.')[0]}' is not installed") from None
    return gymnasium, minari, EpisodeBuffer


def export_minari(data: TensorDict, meta: dict, out: str | Path) -> Path:
    """Write the ccdp dataset (``data``, ``meta``) as a Minari dataset in folder ``out`` (its ``data/`` inside)."""
    gym, minari, EpisodeBuffer = _minari()
    from minari import create_dataset_from_buffers

    out = Path(out)
    obs, chunks = data[keys.OBSERVATION].numpy(), data[keys.ACTION_CHUNK].numpy()
    L, d_a = chunks.shape[1:]
    infos = {keys.MODE: data[keys.MODE].numpy(), keys.FINAL_STATE: data[keys.FINAL_STATE].numpy()}
    if keys.HISTORY in data.keys():
        infos[keys.HISTORY] = data[keys.HISTORY].numpy()
    scenario = {name: data[keys.SCENARIO, name].numpy() for name in data[keys.SCENARIO].keys()}
    episodes = data[EPISODE].numpy()
    buffers = []
    for e in np.unique(episodes):
        rows = np.flatnonzero(episodes == e)
        T = len(rows)
        pad = lambda a: np.concatenate([np.zeros_like(a[:1]), a])  # noqa: E731  (index 0: the reset)
        info = {k: pad(v[rows]) for k, v in infos.items()}
        info["scenario"] = {k: pad(v[rows]) for k, v in scenario.items()}
        buffers.append(EpisodeBuffer(
            id=int(e), observations=np.concatenate([obs[rows], obs[rows[-1:]]]),
            actions=chunks[rows].reshape(T, L * d_a), rewards=[0.0] * (T - 1) + [1.0],
            terminations=[False] * (T - 1) + [True], truncations=[False] * T, infos=info))
    observation_space = gym.spaces.Box(-np.inf, np.inf, obs.shape[1:], obs.dtype)
    action_space = gym.spaces.Box(-np.inf, np.inf, (L * d_a,), chunks.dtype)
    root = Path(tempfile.mkdtemp(prefix=".minari-", dir=out.parent if out.parent.exists() else None))
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no environment spec": a ccdp dataset has none
            dataset = create_dataset_from_buffers(
                f"{NAMESPACE}/{meta['task'].replace('_', '-')}-v0", buffers, observation_space=observation_space,
                action_space=action_space, algorithm_name="ccdp scripted demonstrator", data_format="hdf5",
                description=f"ccdp demonstrations of {meta['task']}: one step per decision")
        dataset.storage.update_metadata({"ccdp_meta": json.dumps({k: v for k, v in meta.items() if k != "checksums"})})
        source = Path(dataset.spec.data_path).parent
        if out.exists():
            shutil.rmtree(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(source), str(out))
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous
        shutil.rmtree(root, ignore_errors=True)
    return out


def import_minari(path: str | Path, task: str) -> tuple[TensorDict, dict]:
    """Read a Minari dataset folder written by :func:`export_minari` back into a ccdp dataset for ``task``."""
    _, minari, _ = _minari()
    from ccdp.tasks import task_class

    path = Path(path)
    data_dir = path / "data"
    if not (data_dir / "metadata.json").is_file():
        raise DataError(f"{path}: not a Minari dataset (no data/metadata.json)")
    dataset = minari.MinariDataset(data_dir)
    stored = dataset.storage.metadata
    if "ccdp_meta" not in stored:
        cls = task_class(task)
        if hasattr(cls, "decisions_from_env_steps"):
            return _import_env_steps(dataset, path, cls)
        raise DataError(f"{path}: missing 'ccdp_meta' (the task, horizon and seed a ccdp dataset records)")
    meta = json.loads(stored["ccdp_meta"])
    if meta.get("task") != task:
        raise DataError(f"{path}: ccdp_meta.task is '{meta.get('task')}', --task asks for '{task}'")
    cls = task_class(task)
    L = meta["horizon"]["predict"]
    rows: list[TensorDict] = []
    for number, episode in enumerate(dataset.iterate_episodes()):
        infos = episode.infos
        needed = [keys.MODE, keys.FINAL_STATE, "scenario"] + ([keys.HISTORY] if meta["horizon"]["history"] else [])
        for name in needed:
            if name not in infos:
                raise DataError(f"{path}: episode {episode.id}: missing infos field '{name}'")
        T = len(episode.actions)
        td = TensorDict({
            keys.OBSERVATION: torch.as_tensor(episode.observations[:T]),
            keys.ACTION_CHUNK: torch.as_tensor(episode.actions).reshape(T, L, cls.action_dim),
            keys.MODE: torch.as_tensor(infos[keys.MODE][1:]),
            keys.FINAL_STATE: torch.as_tensor(infos[keys.FINAL_STATE][1:]),
            EPISODE: torch.full((T,), int(episode.id), dtype=torch.long),
            keys.SCENARIO: TensorDict({k: torch.as_tensor(v[1:]) for k, v in infos["scenario"].items()},
                                      batch_size=[T]),
        }, batch_size=[T])
        if keys.HISTORY in infos:
            td[keys.HISTORY] = torch.as_tensor(infos[keys.HISTORY][1:])
        rows.append(td)
    if not rows:
        raise DataError(f"{path}: holds no episode")
    data = torch.cat(rows)
    meta = {**meta, "rows": data.batch_size[0], "imported_from": str(path)}
    return data, meta


def _import_env_steps(dataset, path: Path, cls) -> tuple[TensorDict, dict]:
    """A dataset of raw env steps (Minari's ``DataCollector`` on the task's gymnasium env), cut into decisions by
    ``cls.decisions_from_env_steps`` at the task's default horizon."""
    from ccdp.demos.dataset import FORMAT_VERSION

    L = cls.default_predict
    rows, dropped = [], 0
    for episode in dataset.iterate_episodes():
        try:
            cut = cls.decisions_from_env_steps(episode.observations, episode.actions, L)
        except ValueError as err:
            raise DataError(f"{path}: episode {episode.id}: {err}") from None
        if cut is None:
            dropped += 1
            continue
        T = len(cut["observation"])
        f32 = lambda name: torch.as_tensor(cut[name], dtype=torch.float32)  # noqa: E731
        rows.append(TensorDict({
            keys.OBSERVATION: f32("observation"), keys.ACTION_CHUNK: f32("action_chunk"),
            keys.MODE: torch.as_tensor(cut["mode"], dtype=torch.long), keys.FINAL_STATE: f32("final_state"),
            EPISODE: torch.full((T,), int(episode.id), dtype=torch.long),
            keys.SCENARIO: TensorDict({"object": f32("scenario/object"), "goal": f32("scenario/goal")},
                                      batch_size=[T]),
        }, batch_size=[T]))
    if not rows:
        raise DataError(f"{path}: no episode reaches the goal ({dropped} episodes of env steps, all dropped)")
    data = torch.cat(rows)
    meta = {"format": FORMAT_VERSION, "task": cls.name, "episodes": len(rows), "seed": None, "split": "demo",
            "first_episode": None, "next_episode": None,
            "horizon": {"history": 0, "predict": L, "execute": cls.default_execute},
            "rows": data.batch_size[0], "dropped_unsuccessful": dropped, "action_dim": cls.action_dim,
            "obs_dim": cls.obs_dim, "imported_from": str(path), "recorded_by": "minari DataCollector (env steps)"}
    return data, meta
