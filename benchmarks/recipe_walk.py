"""Follow a Recipe through one in-process `ccdp run` on a tiny reach2d recipe: every call of a ccdp function that
takes the Recipe (or its compiled Plan) as an argument, or is a method of an object holding it (the recipe's own
accessors excluded). Prints the modules the walk enters, how often, the re-entries (a module entered again after
the walk left it), and the distinct call sites that build a noise schedule or derive a seed.

    python benchmarks/recipe_walk.py TREE TREE/recipes/reach2d/ccdp.yaml OUT_DIR   # TREE: a checkout of ccdp
"""
import collections, sys
from pathlib import Path

root = Path(sys.argv[1]).resolve(); recipe, out = sys.argv[2], sys.argv[3]
sys.path.insert(0, str(root))
SEED_FUNCS = {"expert_seed", "derive", "_synthesis_seed"}
walk, schedule_sites, seed_sites = [], set(), set()

def rel(f):
    return f.split(str(root) + "/", 1)[1]

def carries(frame):
    code = frame.f_code
    if type(frame.f_locals.get("self")).__name__ in ("Recipe", "Plan"):
        return False  # the recipe's own accessors are not a step of the walk
    for name in code.co_varnames[:code.co_argcount + code.co_kwonlyargcount]:
        v = frame.f_locals.get(name)
        if type(v).__name__ in ("Recipe", "Plan"):
            return True
        if name == "self" and type(getattr(v, "recipe", None)).__name__ == "Recipe":
            return True
    return False

def prof(frame, event, arg):
    if event != "call":
        return
    f = frame.f_code.co_filename
    if not f.startswith(str(root) + "/ccdp/"):
        return
    name = frame.f_code.co_name
    back = frame.f_back
    site = f"{rel(back.f_code.co_filename)}:{back.f_lineno}" if back and back.f_code.co_filename.startswith(str(root)) else "?"
    if name == "build_schedule":
        schedule_sites.add(site)
    if name in SEED_FUNCS:
        seed_sites.add(site)
    if carries(frame):
        walk.append(rel(f))

import importlib
main = importlib.import_module("ccdp.cli.parser" if (root / "ccdp/cli/parser.py").exists() else "ccdp.cli").main
sys.setprofile(prof)
rc = main(["run", recipe, "--out", out, "--set", "train.steps=30", "--set", "demos.episodes=10",
           "--set", "experts.recovery.data.states=8", "--set", "experts.recovery.data.actions_per_state=4",
           "--set", "eval.episodes=4", "--set", "eval.batch_size=4"])
sys.setprofile(None)
entries, order, reentries = collections.Counter(), [], 0
prev = None
for m in walk:
    if m != prev:
        entries[m] += 1
        if m in order:
            reentries += 1
        else:
            order.append(m)
    prev = m
print("rc", rc)
print("modules entered:", len(order))
print("entries:", sum(entries.values()), " re-entries (climbs back):", reentries)
print("most entered:", entries.most_common(4))
print("schedule built at", len(schedule_sites), "call sites:", sorted(schedule_sites))
print("seed derived at", len(seed_sites), "call sites:", sorted(seed_sites))
