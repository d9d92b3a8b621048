#!/bin/bash
# The ten largest source files and the ten longest functions of a tree (issue 30's measure):
#   tests/behaviour/sizes.sh [TREE]   (default: this checkout)
set -euo pipefail
tree=${1:-$(cd "$(dirname "$0")/../.." && pwd)}
cd "$tree"
dirs="protocol hal sim firmware-sim host tools"
echo "## ten largest files (lines)"
find $dirs \( -name '*.cpp' -o -name '*.hpp' \) -print0 | xargs -0 wc -l | grep -v ' total$' |
  sort -rn | head -10
echo "## ten longest functions (lines)"
ctags --output-format=json --fields=+ne --c++-kinds=f -R $dirs 2>/dev/null |
  /usr/bin/python3 -c '
import json, sys
rows = []
for line in sys.stdin:
    t = json.loads(line)
    if "end" in t:
        rows.append((t["end"] - t["line"] + 1, t.get("scope", "") + ("::" if t.get("scope") else "") + t["name"], t["path"]))
for n, name, path in sorted(rows, reverse=True)[:10]:
    print(f"{n:6d} {name} ({path})")
'
