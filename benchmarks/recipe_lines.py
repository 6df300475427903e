"""The recipes' size and how much of them is copied: lines, and the share of substantive lines (25 characters
or more, not comments) that stand in another recipe file too.

    python benchmarks/recipe_lines.py TREE      # TREE: a checkout of ccdp
"""
import sys, collections
from pathlib import Path
root = Path(sys.argv[1])
files = sorted(root.glob("recipes/*/*.yaml"))
lines = {f: [l.strip() for l in f.read_text().splitlines()] for f in files}
content = {f: [l for l in ls if len(l) >= 25 and not l.startswith("#")] for f, ls in lines.items()}
count = collections.Counter(l for ls in content.values() for l in set(ls))
total = sum(len(ls) for ls in lines.values()); code = sum(len(ls) for ls in content.values())
copied = sum(1 for ls in content.values() for l in ls if count[l] > 1)
print(f"{len(files)} recipe files, {total} lines ({code} of 25+ characters, not comments); lines that stand in another recipe too: {copied} ({100*copied/code:.0f} %)")
