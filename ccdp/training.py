"""Training every expert of a recipe: ε-prediction MSE, AdamW, cosine LR, EMA weights.

Order of work (a run directory records each finished piece, so ``--resume``
continues where an interrupted run stopped):

1. fit the normalizers on the demonstrations (actions, observations, key
   features) — every expert shares the action normalizer, since the composed
   ε̂ sums the experts' outputs in one action space;
2. train every expert whose data are the demonstrations;
3. for every expert with a ``recovery`` source: synthesize its dataset from
   the trained prior and state experts (:mod:`ccdp.recovery`), then train it
   (a shared network trained on ``[demos, recovery]`` is first trained on the
   demos, then fine-tuned on both).

Seeds: every network is initialized under its own seed, ``expert_seed(train.seed, NAME + "/init")``, and
draws its batches from ``expert_seed(train.seed, NAME)``; ``train.seed`` defaults to the recipe's ``seed``.

Resume: every checkpoint records what it was trained from (:func:`expert_record`). ``train_run(...,
resume=True)`` keeps an expert whose record the recipe reproduces, retrains (and prints why) one whose
record differs — and every expert trained on data it synthesized or on top of it (``residual``) — and
continues an interrupted training from its in-progress checkpoint ``experts/NAME.partial.pt``, written
atomically every ``save_every`` steps and on Ctrl-C. Everything is checked before the first write.

The run directory (layout, checkpoints, what ``--resume`` keeps) is :mod:`ccdp.run`.
"""

from __future__ import annotations

import copy
import csv
import json
import math
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from ccdp import keys
from ccdp.diffusion import NoiseSchedule, build_sampler, build_schedule, without_corrector
from ccdp.errors import CheckpointError
from ccdp.experts import Expert, Normalizer
from ccdp.experts.checkpoint import (CHECKPOINT_FORMAT, atomic_save, safe_load, schedule_record, text_hash, versions,
                                     write_json)
from ccdp.recipe import Recipe, data_sources
from ccdp.recovery import hole_ratio, synthesize
from ccdp.regions import region_labels
from ccdp.run import (RUN_FILES, Normalizers, build_networks, clear_run, demos_fingerprint, expert_path, expert_record,  # noqa: F401
                      expert_seed, load_expert_weights, load_normalizers, normalized_feature, partial_path,
                      plan_training, replace_whole, save_expert, save_normalizers, save_region_frequencies,
                      stage_path, train_seed_of, typed_experts)
from ccdp.tasks import task_info

__all__ = ["CHECKPOINT_FORMAT", "atomic_save", "safe_load", "write_json", "train_run", "fit_expert", "build_networks",
           "expert_seed", "typed_experts", "Normalizers", "load_expert_weights", "load_normalizers", "replace_whole"]

SAVE_EVERY = 500  # optimizer steps between two in-progress checkpoints


# ------------------------------------------------------------------ the recipe
def demo_rows(recipe: Recipe, demos: TensorDict, normalizers: Normalizers) -> TensorDict:
    """Training rows from the demonstrations: normalized action + every condition they carry."""
    rows = TensorDict({"action": normalizers.action.normalize(demos[keys.ACTION_CHUNK]),
                       keys.OBSERVATION: demos[keys.OBSERVATION]}, batch_size=demos.batch_size)
    if recipe.horizon.history:
        rows[keys.HISTORY] = demos[keys.HISTORY]
    if recipe.selector:
        info = task_info(recipe.task)
        low, high = info.action_bounds
        rows[keys.REGION] = region_labels(demos, recipe.selector, info.num_modes, low, high)
    return rows


def merge_rows(sources: list[TensorDict], conditions: list[str],
               widths: dict[str, int] | None = None) -> tuple[TensorDict, dict[str, torch.Tensor]]:
    """Concatenate data sources; a condition a source lacks is zero-filled and marked absent (null).

    ``widths`` gives the flat size of conditions that no source carries (e.g. a shared network's ``failure``
    while it first learns from the demonstrations alone).
    """
    given = dict(widths or {})
    widths = {c: next((r[keys.CONDITION_KEYS[c]].shape[-1] for r in sources if keys.CONDITION_KEYS[c] in r.keys()),
                      given.get(c)) for c in conditions}
    merged, present = [], {c: [] for c in conditions}
    for rows in sources:
        n = rows.batch_size[0]
        out = TensorDict({"action": rows["action"]}, batch_size=[n])
        for c in conditions:
            key = keys.CONDITION_KEYS[c]
            carried = key in rows.keys()
            out[key] = rows[key] if carried else torch.zeros(n, widths[c])
            present[c].append(torch.full((n,), carried, dtype=torch.bool))
        merged.append(out)
    return torch.cat(merged), {c: torch.cat(p) for c, p in present.items()}


def source_weights(tables: list[TensorDict]) -> torch.Tensor:
    """Row weights giving every data source the same share of each batch (300 demonstrations are not
    drowned by 50 000 recovery pairs)."""
    return torch.cat([torch.full((t.batch_size[0],), 1.0 / t.batch_size[0]) for t in tables])


# ------------------------------------------------------------------ the loop
def fit_expert(expert: Expert, rows: TensorDict, present: dict[str, torch.Tensor], train: dict,
               schedule: NoiseSchedule, *, seed: int, desc: str, log: "LossLog", progress: bool = True,
               row_weights: torch.Tensor | None = None, action_normalizer: Normalizer | None = None,
               resume_from: dict | None = None, save_state: Callable[[dict], None] | None = None,
               save_every: int = SAVE_EVERY) -> Expert:
    """Train ``expert`` on ``rows`` (ε-prediction MSE) and load its EMA weights; returns it.

    Null conditions of a nullable expert: a condition that every row carries is dropped with probability
    ``condition_dropout``; a condition that only some rows carry (a shared network's ``failure``, present in
    the recovery rows only) is null exactly where it is absent, so its null is learned from the rows that
    lack it (the demonstrations) and never from recovery rows whose actions avoid some failure.
    ``row_weights`` [M]: draw each batch with replacement in proportion to them (e.g. equal shares per data
    source); by default every epoch is a fresh permutation.

    ``action_normalizer``: the run's, copied into the expert (it travels in its state; the MLP's
    ``offset_from`` maps z into its space). ``save_state(train_state)`` is called every ``save_every``
    steps, on Ctrl-C (then the KeyboardInterrupt goes on) and at the end; ``resume_from`` (such a
    ``train_state``) continues that training exactly where it stopped: the result equals an uninterrupted run.
    """
    g = torch.Generator().manual_seed(seed)
    conditions = list(expert.conditions)
    for c in conditions:  # fit condition normalizers on the rows where the condition is present
        values = rows[keys.CONDITION_KEYS[c]][present[c]]
        if values.shape[0]:
            expert.normalizers[c].fit(values)
    if action_normalizer is not None:
        expert.core.set_action_normalizer(action_normalizer)
    else:
        expert.core.sync_offset_space()
    absent = {c: (~present[c]) for c in conditions if not present[c].all()}
    if absent and not expert.nullable:
        missing = ", ".join(sorted(absent))
        raise CheckpointError(f"{desc}: some training rows lack the condition(s) {missing}; "
                              "give the expert condition_dropout > 0 so it can learn the null condition")
    M = rows.batch_size[0]
    batch = min(int(train["batch_size"]), M)
    steps = int(train.get("steps") or 0) or max(1, int(train["epochs"]) * math.ceil(M / batch))
    params = [p for p in expert.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=float(train["lr"]), weight_decay=float(train["weight_decay"]))
    warmup = min(100, steps // 10)
    lr_at = lambda s: (s + 1) / max(warmup, 1) if s < warmup else 0.5 * (1 + math.cos(math.pi * (s - warmup) / max(steps - warmup, 1)))  # noqa: E731
    lr_sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_at)
    ema = copy.deepcopy(expert).requires_grad_(False)
    decay = float(train["ema"])
    dropout = float(getattr(expert, "condition_dropout", 0.0))
    T = schedule.num_steps
    order = torch.randperm(M, generator=g)
    cursor, start = 0, 0
    if resume_from is not None:
        expert.load_state_dict(resume_from["weights"])
        ema.load_state_dict(resume_from["ema"])
        opt.load_state_dict(resume_from["optimizer"])
        lr_sched.load_state_dict(resume_from["lr_schedule"])
        g.set_state(resume_from["generator"])
        order, cursor, start = resume_from["order"].clone(), int(resume_from["cursor"]), int(resume_from["step"])

    def train_state(step: int) -> dict:
        return {"step": step, "steps": steps, "weights": expert.state_dict(), "ema": ema.state_dict(),
                "optimizer": opt.state_dict(), "lr_schedule": lr_sched.state_dict(), "generator": g.get_state(),
                "order": order.clone(), "cursor": cursor}

    bar = tqdm(range(start, steps), desc=desc, unit="step", disable=None if progress else True, leave=False,
               initial=start, total=steps)
    expert.train()
    done = start
    try:
        for step in bar:
            if row_weights is not None:
                idx = torch.multinomial(row_weights, batch, replacement=True, generator=g)
            else:
                if cursor + batch > M:
                    order, cursor = torch.randperm(M, generator=g), 0
                idx = order[cursor:cursor + batch]
                cursor += batch
            a0 = rows["action"][idx]
            t = torch.randint(0, T, (batch,), generator=g)
            noise = torch.randn(a0.shape, generator=g)
            a_t = schedule.add_noise(a0, noise, t)
            conds = {c: rows[keys.CONDITION_KEYS[c]][idx] for c in conditions}
            null = None
            if expert.nullable:
                null = {c: ~present[c][idx] if c in absent else torch.rand(batch, generator=g) < dropout
                        for c in conditions}
            loss = torch.nn.functional.mse_loss(expert.predict(a_t, t, conds, null_mask=null), noise)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            lr_sched.step()
            with torch.no_grad():
                w = min(decay, (1 + step) / (10 + step))
                for pe, p in zip(ema.parameters(), expert.parameters()):
                    pe.lerp_(p, 1 - w)
                for be, b in zip(ema.buffers(), expert.buffers()):
                    be.copy_(b)
            done = step + 1
            if step % 25 == 0 or step == steps - 1:
                log.write(desc, step, loss.item(), lr_sched.get_last_lr()[0])
                bar.set_postfix(loss=f"{loss.item():.4f}")
            if save_state is not None and save_every and done % save_every == 0 and done < steps:
                save_state(train_state(done))
    except KeyboardInterrupt:
        if save_state is not None:
            save_state(train_state(done))
        raise
    finally:
        bar.close()
    final = train_state(done)
    expert.load_state_dict(ema.state_dict())
    expert.eval()
    expert.train_state = final  # kept for the checkpoint (not a module attribute that state_dict sees)
    return expert


class LossLog:
    """Appends (expert, step, loss, lr) rows to RUN/train_log.csv."""

    def __init__(self, path: Path):
        self.path = path
        new = not path.exists()
        self.file = path.open("a", newline="")
        self.writer = csv.writer(self.file)
        if new:
            self.writer.writerow(["expert", "step", "loss", "lr"])

    def write(self, expert: str, step: int, loss: float, lr: float) -> None:
        self.writer.writerow([expert, step, f"{loss:.6f}", f"{lr:.3e}"])
        self.file.flush()

    def close(self) -> None:
        self.file.close()


# ------------------------------------------------------------------ a whole run
def train_run(recipe: Recipe, run: str | Path, demos: TensorDict, *, resume: bool = False,
              progress: bool = True, save_every: int = SAVE_EVERY) -> dict[str, Expert]:
    """Train every expert of ``recipe`` on ``demos`` into the run directory ``run``; returns the experts.

    Without ``resume`` the run's own files (not ``RUN/demos``) are removed first. With it, what is kept and
    what is retrained is decided (and printed) before anything is written."""
    run = Path(run)
    experts = build_networks(recipe)
    plan = plan_training(recipe, run, demos, resume, experts)
    for note in plan["notes"]:
        print(f"resume: {note}", flush=True)
    run.mkdir(parents=True, exist_ok=True)
    (run / "TRAINED").unlink(missing_ok=True)
    if not resume:
        clear_run(run)
    own_recipe = recipe.source is not None and Path(recipe.source).resolve() == (run / "recipe.yaml").resolve()
    recipe.save(run / "recipe.yaml")
    if recipe.source is not None and not (own_recipe and (run / "source.txt").exists()):
        (run / "source.txt").write_text(str(recipe.source) + "\n")  # where the recipe came from, for the results
    normalizers, records, keep, partials = plan["normalizers"], plan["records"], plan["keep"], plan["partials"]
    for name in (n for n, kept in keep.items() if kept):  # a finished expert needs no in-progress state
        for stale in (partial_path(run, name, "demos"), partial_path(run, name, "recovery"), stage_path(run, name)):
            stale.unlink(missing_ok=True)
    save_normalizers(run, normalizers, plan["demos"])
    torch.manual_seed(train_seed_of(recipe))
    schedule = build_schedule(recipe.diffusion)
    stored_schedule = schedule_record(recipe.diffusion, schedule.betas)
    recipe_hash = text_hash(recipe.to_yaml())
    specs = typed_experts(recipe)
    base_rows = demo_rows(recipe, demos, normalizers)
    if recipe.selector:  # DP*: the demonstrated share of every region, for `mode: frequency`
        save_region_frequencies(run, base_rows[keys.REGION])
    log = LossLog(run / "train_log.csv")
    train_seed = train_seed_of(recipe)

    def save(name: str, path: Path | None = None) -> None:
        save_expert(run, name, experts[name], specs[name], record=records[name], schedule=stored_schedule,
                    recipe_hash=recipe_hash, path=path)

    def fit(name: str, phase: str, rows, present, seed: int, **kw) -> None:
        ppath = partial_path(run, name, phase)

        def save_state(state: dict) -> None:
            atomic_save({"format": CHECKPOINT_FORMAT, "name": name, "record": records[name], "train_state": state,
                         "diffusion": stored_schedule, "versions": versions(), "recipe_hash": recipe_hash}, ppath)

        fit_expert(experts[name], rows, present, recipe.train_for(name), schedule, seed=seed, desc=name, log=log,
                   progress=progress, action_normalizer=normalizers.action, resume_from=partials.get((name, phase)),
                   save_state=save_state, save_every=save_every, **kw)

    try:
        # phase 1: the experts that learn from the demonstrations (alone or first)
        for name, spec in specs.items():
            if keep[name]:
                load_expert_weights(run, name, experts[name], recipe.diffusion)
                continue
            sources = data_sources(spec)
            if not any(s["source"] == "demos" for s in sources):
                continue
            single = all(s["source"] == "demos" for s in sources)
            if not single and partials.get((name, "stage")):
                load_expert_weights(run, name, experts[name], recipe.diffusion, path=stage_path(run, name))
                continue
            rows, present = merge_rows([base_rows], list(experts[name].conditions), experts[name].condition_dims)
            fit(name, "demos", rows, present, expert_seed(train_seed, name))
            save(name, None if single else stage_path(run, name))
            partial_path(run, name, "demos").unlink(missing_ok=True)
        # phase 2: synthesize recovery data, then train (or fine-tune) on every source
        for name, spec in specs.items():
            sources = data_sources(spec)
            if all(s["source"] == "demos" for s in sources) or keep[name]:
                continue
            tables, recovery_rows = [], None
            for i, source in enumerate(sources):
                if source["source"] == "demos":
                    tables.append(base_rows)
                    continue
                rows, stats = synthesize_for(recipe, experts, source, demos, normalizers, schedule,
                                             seed=expert_seed(train_seed, f"{name}/recovery{i}"), progress=progress)
                tables.append(rows)
                recovery_rows = rows
                write_json({"sources": [stats]}, run / "recovery" / f"{name}.json")
            rows, present = merge_rows(tables, list(experts[name].conditions), experts[name].condition_dims)
            fit(name, "recovery", rows, present, expert_seed(train_seed, name + "/recovery"),
                row_weights=source_weights(tables) if len(tables) > 1 else None)
            save(name)
            partial_path(run, name, "recovery").unlink(missing_ok=True)
            stage_path(run, name).unlink(missing_ok=True)
            check_holes(recipe, run, name, experts, recovery_rows, demos, normalizers, schedule,
                        seed=expert_seed(train_seed, name + "/check"))
    except KeyboardInterrupt:
        print(f"interrupted: the finished experts and an in-progress checkpoint are in {run / 'experts'}; "
              "continue with --resume", flush=True)
        raise
    finally:
        log.close()
    (run / "TRAINED").write_text("ok\n")
    return experts


def synthesize_for(recipe: Recipe, experts: dict[str, Expert], source: dict, demos: TensorDict,
                   normalizers: Normalizers, schedule: NoiseSchedule, *, seed: int, progress: bool):
    sampler = build_sampler(without_corrector(source.get("sampler") or recipe.sampler), schedule)
    feature = recipe.failures["feature"]
    if progress:
        print(f"synthesizing recovery data ({source['states']} states x {source['actions_per_state']} actions)")
    return synthesize(experts, source, demos, feature=feature, action_normalizer=normalizers.action,
                      observation_normalizer=normalizers.observation, sampler=sampler,
                      action_shape=recipe.action_shape, generator=torch.Generator().manual_seed(seed),
                      task=recipe.task)


def check_holes(recipe: Recipe, run: Path, name: str, experts: dict[str, Expert], rows: TensorDict,
                demos: TensorDict, normalizers: Normalizers, schedule: NoiseSchedule, *, seed: int,
                samples: int = 256) -> None:
    """Record how much the recovery expert avoids its conditioning failure (1 = no hole learned)."""
    source = next(s for s in data_sources(recipe.experts[name]) if s["source"] == "recovery")
    g = torch.Generator().manual_seed(seed)
    pick = torch.randint(rows.batch_size[0], (min(samples, rows.batch_size[0]),), generator=g)
    check = hole_ratio(experts[name], experts[source["prior"]], rows[keys.FAILURE_CONDITION][pick],
                       feature=recipe.failures["feature"], demos=demos, delta_z=float(source["delta_z"]),
                       action_normalizer=normalizers.action, sampler=build_sampler(without_corrector(recipe.sampler), schedule),
                       action_shape=recipe.action_shape, generator=g, observations=rows[keys.OBSERVATION][pick],
                       task=recipe.task)
    path = run / "recovery" / f"{name}.json"
    record = json.loads(path.read_text()) if path.exists() else {}
    record["check"] = check
    write_json(record, path)
