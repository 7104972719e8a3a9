#!/usr/bin/env bash
# Interleaved A/B of the detection bench: a baseline commit against the working tree.
#
#   tools/bench_ab.sh BASE_REV [ROUNDS]        # e.g. tools/bench_ab.sh dbc06b7 3
#   FILTER='detect/(full|adversarial)/1-thread' tools/bench_ab.sh BASE_REV 5
#
# Builds BASE_REV in its own worktree and target directory (never share a target directory
# between two checkouts: cargo's freshness check mixes their crates), builds this tree's bench,
# then runs `detect/full` (or the criterion filter $FILTER) of base and new alternately ROUNDS
# times (default 3) and the `detect/stage` groups once each, and prints per bench the rounds and the median of each side
# with their ratio. On these shared machines single runs vary by ±15 %; only interleaved
# medians are quoted in docs/performance.md. Writes raw criterion output to $OUT
# (default out/bench-ab). Never run by CI.
set -euo pipefail
base_rev=${1:?usage: tools/bench_ab.sh BASE_REV [ROUNDS]}
rounds=${2:-3}
filter=${FILTER:-detect/full}
root=$(git rev-parse --show-toplevel)
out=${OUT:-$root/out/bench-ab}
wt=${BASE_WORKTREE:-$root/out/bench-ab-base}
base_target=${BASE_TARGET:-$root/out/bench-ab-base-target}
mkdir -p "$out"
# Rounds of an earlier run must not enter this run's medians.
rm -f "$out"/base_*.txt "$out"/new_*.txt

bench_binary() { # $1: checkout, $2: target dir
    (cd "$1" && CARGO_TARGET_DIR="$2" cargo bench -p microfid-benches --bench detect --no-run \
        --message-format=json 2>/dev/null) |
        python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "detect" and m.get("executable"):
        print(m["executable"])' | tail -1
}

if [ ! -d "$wt" ]; then
    git -C "$root" worktree add --detach "$wt" "$base_rev" >/dev/null
else
    git -C "$wt" checkout --detach -q "$base_rev"
fi
echo "building base $base_rev in $wt"
base_bin=$(bench_binary "$wt" "$base_target")
echo "building new (working tree)"
new_bin=$(bench_binary "$root" "${CARGO_TARGET_DIR:-$root/target}")

run() { # $1: side, $2: binary, $3: dir, $4: filter, $5: file
    (cd "$3" && "$2" --bench "$4" --warm-up-time 1 --measurement-time 3 --noplot 2>&1 |
        grep -E "^detect|time:" > "$out/$5")
}
for r in $(seq 1 "$rounds"); do
    echo "round $r/$rounds ($(uptime | sed 's/.*load/load/'))"
    run base "$base_bin" "$wt" "$filter" "base_full_$r.txt"
    run new "$new_bin" "$root" "$filter" "new_full_$r.txt"
done
run base "$base_bin" "$wt" detect/stage base_stage.txt
run new "$new_bin" "$root" detect/stage new_stage.txt

python3 - "$out" <<'PY'
import glob, re, statistics, sys
out = sys.argv[1]
units = {"ns": 1e-6, "µs": 1e-3, "us": 1e-3, "ms": 1.0, "s": 1e3}
def parse(path):
    d, name = {}, None
    for line in open(path):
        if line.startswith("detect"):
            name = line.split()[0]
        m = re.search(r"time:\s+\[\S+ \S+ (\S+) (\S+)", line)
        if m and name:
            d[name] = float(m.group(1)) * units[m.group(2)]
            name = None
    return d
for kind in ("full", "stage"):
    base = [parse(p) for p in sorted(glob.glob(f"{out}/base_{kind}*.txt"))]
    new = [parse(p) for p in sorted(glob.glob(f"{out}/new_{kind}*.txt"))]
    for k in base[0]:
        b = [x[k] for x in base if k in x]
        n = [x[k] for x in new if k in x]
        if not n:
            continue
        mb, mn = statistics.median(b), statistics.median(n)
        print(f"{k:40s} base {' '.join(f'{v:7.3f}' for v in b)} (median {mb:7.3f}) | "
              f"new {' '.join(f'{v:7.3f}' for v in n)} (median {mn:7.3f}) | ratio {mn / mb:.3f}")
    # Groups only the new side has (no ratio).
    for k in (new[0] if new else {}):
        if k not in base[0]:
            n = [x[k] for x in new if k in x]
            print(f"{k:40s} new only {' '.join(f'{v:7.3f}' for v in n)} (median {statistics.median(n):7.3f})")
PY
