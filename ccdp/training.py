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

Run directory::

    RUN/recipe.yaml          the resolved recipe
    RUN/normalizers.pt       action / observation / key-feature normalizers
    RUN/experts/NAME.pt      one checkpoint per trained network (EMA weights)
    RUN/recovery/NAME.json   recovery-dataset statistics and the hole check
    RUN/train_log.csv        expert, phase, step, loss, lr
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import tempfile
import zlib
from pathlib import Path

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from ccdp import keys
from ccdp.diffusion import NoiseSchedule, build_sampler, build_schedule
from ccdp.errors import CheckpointError
from ccdp.experts import Expert, ExpertView, Normalizer, build_expert
from ccdp.recipe import Recipe, data_sources
from ccdp.regions import region_labels
from ccdp.recovery import feature_normalizer, hole_ratio, synthesize
from ccdp.tasks import task_info

CHECKPOINT_FORMAT = 1


# ----------------------------------------------------------------- checkpoints
def write_json(obj: dict, path: str | Path) -> Path:
    """JSON to a temporary file in the same directory, then rename (as :func:`atomic_save`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
    return path


def atomic_save(obj, path: Path) -> None:
    """torch.save to a temporary file in the same directory, then rename: never a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def safe_load(path: Path) -> dict:
    """torch.load(weights_only=True) with a clear error for a missing or corrupt file."""
    if not path.is_file():
        raise CheckpointError(f"{path}: missing checkpoint")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001  (any unpickling failure is a corrupt file)
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(err).__name__})") from None
    if not isinstance(obj, dict) or obj.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a ccdp checkpoint (format {CHECKPOINT_FORMAT})")
    return obj


# ------------------------------------------------------------------ the recipe
def expert_seed(seed: int, name: str) -> int:
    """A per-expert seed that does not depend on the order experts are trained in."""
    return (int(seed) * 1_000_003 + zlib.crc32(name.encode())) % (2**31)


def typed_experts(recipe: Recipe) -> dict[str, dict]:
    """The experts that own a network (views ``{from: net}`` excluded)."""
    return {n: s for n, s in recipe.experts.items() if "from" not in s}


def build_networks(recipe: Recipe) -> dict[str, Expert]:
    """Every expert of the recipe, untrained: typed experts own networks, views share them."""
    shapes = recipe.condition_shapes()
    experts: dict[str, Expert] = {}
    for name, spec in typed_experts(recipe).items():
        conds = {c: shapes[c] for c in spec.get("conditions", [])}
        experts[name] = build_expert(spec, action_shape=recipe.action_shape, condition_shapes=conds, name=name)
    for name, spec in recipe.experts.items():
        if "from" in spec:
            experts[name] = ExpertView(experts[spec["from"]], conditions=list(spec.get("conditions", [])), name=name)
        elif "residual" in spec:
            experts[name].core.set_residual_base(experts[spec["residual"]].core)  # mlp: zero_init starts Δ at 0
    return experts


# ------------------------------------------------------------------ datasets
class Normalizers(torch.nn.Module):
    """The run-wide normalizers (the units every expert and δ_z agree on)."""

    def __init__(self, action: Normalizer, observation: Normalizer, key_feature: Normalizer):
        super().__init__()
        self.action, self.observation, self.key_feature = action, observation, key_feature

    @classmethod
    def fit(cls, demos: TensorDict, feature: str, action_bounds) -> "Normalizers":
        """Actions are normalized by the env's action bounds (a physical range, so that x0 clipping at ±1
        keeps samples inside the workspace); observations and key features by the demonstrations' range."""
        low, high = (torch.as_tensor(b, dtype=torch.float32) for b in action_bounds)
        action = Normalizer(low.shape[-1]).fit(torch.stack([low, high]))
        return cls(action, Normalizer(demos[keys.OBSERVATION].shape[-1]).fit(demos[keys.OBSERVATION]),
                   feature_normalizer(feature, demos, action))

    @classmethod
    def empty(cls, action_dim: int, obs_dim: int, feature_dim: int) -> "Normalizers":
        return cls(Normalizer(action_dim), Normalizer(obs_dim), Normalizer(feature_dim))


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
               row_weights: torch.Tensor | None = None) -> Expert:
    """Train ``expert`` on ``rows`` (ε-prediction MSE) and load its EMA weights; returns it.

    Null conditions of a nullable expert: a condition that every row carries is dropped with probability
    ``condition_dropout``; a condition that only some rows carry (a shared network's ``failure``, present in
    the recovery rows only) is null exactly where it is absent, so its null is learned from the rows that
    lack it (the demonstrations) and never from recovery rows whose actions avoid some failure.
    ``row_weights`` [M]: draw each batch with replacement in proportion to them (e.g. equal shares per data
    source); by default every epoch is a fresh permutation.
    """
    g = torch.Generator().manual_seed(seed)
    conditions = list(expert.conditions)
    for c in conditions:  # fit condition normalizers on the rows where the condition is present
        values = rows[keys.CONDITION_KEYS[c]][present[c]]
        if values.shape[0]:
            expert.normalizers[c].fit(values)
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
    cursor = 0
    bar = tqdm(range(steps), desc=desc, unit="step", disable=None if progress else True, leave=False)
    expert.train()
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
        if step % 25 == 0 or step == steps - 1:
            log.write(desc, step, loss.item(), lr_sched.get_last_lr()[0])
            bar.set_postfix(loss=f"{loss.item():.4f}")
    bar.close()
    expert.load_state_dict(ema.state_dict())
    expert.eval()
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
def expert_path(run: Path, name: str) -> Path:
    return run / "experts" / f"{name}.pt"


def save_expert(run: Path, name: str, expert: Expert, spec: dict) -> None:
    atomic_save({"format": CHECKPOINT_FORMAT, "name": name, "spec": json.loads(json.dumps(spec)),
                 "state_dict": expert.state_dict()}, expert_path(run, name))


def load_expert_weights(run: Path, name: str, expert: Expert) -> None:
    state = safe_load(expert_path(run, name))
    try:
        expert.load_state_dict(state["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"{expert_path(run, name)}: does not match the recipe's expert '{name}' "
                              f"({str(err).splitlines()[0]})") from None
    expert.eval()


def save_normalizers(run: Path, normalizers: Normalizers) -> None:
    atomic_save({"format": CHECKPOINT_FORMAT, "state_dict": normalizers.state_dict()}, run / "normalizers.pt")


def normalized_feature(recipe: Recipe) -> str:
    """The key feature whose normalizer a run stores: DP*'s region memory is measured in action space."""
    feature = recipe.failures["feature"]
    return feature if feature != "region" else "action"


def load_normalizers(run: Path, recipe: Recipe) -> Normalizers:
    info = task_info(recipe.task)
    dims = info.key_feature_dims(recipe.horizon.predict)
    feature_dim = dims[normalized_feature(recipe)]
    normalizers = Normalizers.empty(info.action_dim, info.cls.obs_dim, feature_dim)
    state = safe_load(run / "normalizers.pt")
    try:
        normalizers.load_state_dict(state["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"{run / 'normalizers.pt'}: does not match the recipe ({err})") from None
    return normalizers


def save_region_frequencies(run: Path, regions: torch.Tensor) -> None:
    """``RUN/regions.json``: the share of the demonstration rows in each region (one-hot ``regions`` [M, R])."""
    counts = regions.sum(0)
    write_json({"counts": counts.long().tolist(), "frequencies": (counts / counts.sum()).tolist()},
               run / "regions.json")


def train_run(recipe: Recipe, run: str | Path, demos: TensorDict, *, resume: bool = False,
              progress: bool = True) -> dict[str, Expert]:
    """Train every expert of ``recipe`` on ``demos`` into the run directory ``run``; returns the experts."""
    run = Path(run)
    run.mkdir(parents=True, exist_ok=True)
    recipe.save(run / "recipe.yaml")
    if recipe.source is not None:  # where the recipe came from, for the results JSON
        (run / "source.txt").write_text(str(recipe.source) + "\n")
    torch.manual_seed(recipe.seed)
    synth_feature = normalized_feature(recipe)
    if resume and (run / "normalizers.pt").exists():
        normalizers = load_normalizers(run, recipe)
    else:
        normalizers = Normalizers.fit(demos, synth_feature, task_info(recipe.task).action_bounds)
        save_normalizers(run, normalizers)
    schedule = build_schedule(recipe.diffusion)
    experts = build_networks(recipe)
    specs = typed_experts(recipe)
    base_rows = demo_rows(recipe, demos, normalizers)
    if recipe.selector:  # DP*: the demonstrated share of every region, for `mode: frequency`
        save_region_frequencies(run, base_rows[keys.REGION])
    log = LossLog(run / "train_log.csv")
    train_seed = recipe.train.get("seed")
    train_seed = recipe.seed if train_seed is None else int(train_seed)
    try:
        # phase 1: the experts that learn from the demonstrations (alone or first)
        for name, spec in specs.items():
            if resume and expert_path(run, name).exists():
                load_expert_weights(run, name, experts[name])
                continue
            sources = data_sources(spec)
            if not any(s["source"] == "demos" for s in sources):
                continue
            rows, present = merge_rows([base_rows], list(experts[name].conditions), experts[name].condition_dims)
            fit_expert(experts[name], rows, present, recipe.train_for(name), schedule,
                       seed=expert_seed(train_seed, name), desc=name, log=log, progress=progress)
            if all(s["source"] == "demos" for s in sources):
                save_expert(run, name, experts[name], spec)
        # phase 2: synthesize recovery data, then train (or fine-tune) on every source
        for name, spec in specs.items():
            sources = data_sources(spec)
            if all(s["source"] == "demos" for s in sources) or (resume and expert_path(run, name).exists()):
                continue
            tables, recovery_rows = [], None
            for i, source in enumerate(sources):
                if source["source"] == "demos":
                    tables.append(base_rows)
                    continue
                rows, stats = synthesize_for(recipe, experts, source, demos, normalizers, schedule,
                                             seed=expert_seed(train_seed, f"{name}/recovery{i}"), progress=progress)
                (run / "recovery").mkdir(exist_ok=True)
                tables.append(rows)
                recovery_rows = rows
                stats_path = run / "recovery" / f"{name}.json"
                stats_path.write_text(json.dumps({"sources": [stats]}, indent=2))
            rows, present = merge_rows(tables, list(experts[name].conditions), experts[name].condition_dims)
            fit_expert(experts[name], rows, present, recipe.train_for(name), schedule,
                       seed=expert_seed(train_seed, name + "/recovery"), desc=name, log=log, progress=progress,
                       row_weights=source_weights(tables) if len(tables) > 1 else None)
            save_expert(run, name, experts[name], spec)
            check_holes(recipe, run, name, experts, recovery_rows, demos, normalizers, schedule,
                        seed=expert_seed(train_seed, name + "/check"))
    finally:
        log.close()
    (run / "TRAINED").write_text("ok\n")
    return experts


def synthesize_for(recipe: Recipe, experts: dict[str, Expert], source: dict, demos: TensorDict,
                   normalizers: Normalizers, schedule: NoiseSchedule, *, seed: int, progress: bool):
    sampler = build_sampler(source.get("sampler") or recipe.sampler, schedule)
    feature = recipe.failures["feature"]
    if progress:
        print(f"synthesizing recovery data ({source['states']} states x {source['actions_per_state']} actions)")
    return synthesize(experts, source, demos, feature=feature, action_normalizer=normalizers.action,
                      observation_normalizer=normalizers.observation, sampler=sampler,
                      action_shape=recipe.action_shape, generator=torch.Generator().manual_seed(seed))


def check_holes(recipe: Recipe, run: Path, name: str, experts: dict[str, Expert], rows: TensorDict,
                demos: TensorDict, normalizers: Normalizers, schedule: NoiseSchedule, *, seed: int,
                samples: int = 256) -> None:
    """Record how much the recovery expert avoids its conditioning failure (1 = no hole learned)."""
    source = next(s for s in data_sources(recipe.experts[name]) if s["source"] == "recovery")
    g = torch.Generator().manual_seed(seed)
    pick = torch.randint(rows.batch_size[0], (min(samples, rows.batch_size[0]),), generator=g)
    check = hole_ratio(experts[name], experts[source["prior"]], rows[keys.FAILURE_CONDITION][pick],
                       feature=recipe.failures["feature"], demos=demos, delta_z=float(source["delta_z"]),
                       action_normalizer=normalizers.action, sampler=build_sampler(recipe.sampler, schedule),
                       action_shape=recipe.action_shape, generator=g, observations=rows[keys.OBSERVATION][pick])
    path = run / "recovery" / f"{name}.json"
    record = json.loads(path.read_text()) if path.exists() else {}
    record["check"] = check
    path.write_text(json.dumps(record, indent=2))


def cli_train(args) -> int:
    from ccdp.data import load_demos
    from ccdp.recipe import load_recipe

    recipe = load_recipe(args.recipe, overrides=args.set or [], quick=args.quick)
    run = Path(args.out)
    demos_dir = Path(args.demos) if args.demos else run / "demos"
    demos, _ = load_demos(demos_dir, horizon=recipe.horizon.as_dict(), task=recipe.task)
    if run.exists() and (run / "TRAINED").exists() and not args.resume:
        from ccdp.errors import CCDPError

        raise CCDPError(f"{run}: already holds a trained run; pass --resume or choose another --out")
    train_run(recipe, run, demos, resume=args.resume)
    print(f"trained {len(typed_experts(recipe))} network(s) -> {run}")
    return 0
