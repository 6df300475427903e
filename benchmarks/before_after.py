"""Two trees of runs made by two versions of ccdp from the same commands, compared: every ``results.json`` (less
the fields that name where a file lies) and every expert checkpoint both hold (weights and training record).

    python benchmarks/before_after.py OLD_TREE NEW_TREE

Prints one line per results file and per differing checkpoint, then ``ALL EQUAL`` or ``DIFFERENCES`` (exit 1).
"""

import argparse
import json
import sys
from pathlib import Path

import torch

PATH_FIELDS = {"run", "path", "source", "recipe"}  # where the recipe file or the run lies


def without_paths(value):
    if isinstance(value, dict):
        return {k: without_paths(v) for k, v in value.items() if k not in PATH_FIELDS}
    if isinstance(value, list):
        return [without_paths(v) for v in value]
    return value


def same_checkpoint(a: Path, b: Path) -> bool:
    x, y = (torch.load(p, map_location="cpu", weights_only=True) for p in (a, b))
    sa, sb = x["state_dict"], y["state_dict"]
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa) and x.get("record") == y.get("record")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    args = parser.parse_args()
    ok = True
    for path in sorted(args.old.rglob("results.json")):
        other = args.new / path.relative_to(args.old)
        if not other.exists():
            print(f"{path.relative_to(args.old)}: missing in {args.new}")
            ok = False
            continue
        a, b = json.loads(path.read_text()), json.loads(other.read_text())
        equal = without_paths(a) == without_paths(b)
        print(f"{path.relative_to(args.old)}: results equal={equal} bytes equal={path.read_bytes() == other.read_bytes()}")
        ok &= equal
    compared = 0
    for path in sorted(args.old.rglob("experts/*.pt")):
        other = args.new / path.relative_to(args.old)
        if other.exists() and ".partial." not in path.name:
            compared += 1
            if not same_checkpoint(path, other):
                print(f"{path.relative_to(args.old)}: checkpoint differs")
                ok = False
    print(f"{compared} checkpoints compared; " + ("ALL EQUAL" if ok else "DIFFERENCES"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
