#!/usr/bin/env bash
# Criterion benchmarks of an earlier commit beside the working tree's, as ratios (new / old):
# this project's development machine drifts by up to 2x between spells, so a speed-up is read
# as a ratio against the previous code measured in the same minutes (benches/README.md).
#
#   scripts/bench_against.sh REV FILTER [ROUNDS] [MODE]
#
#   REV     the commit to compare against; its bench binary is built from its own bench files
#           in a worktree and target folder of its own (target/against/<short hash>), so the
#           two builds never share artifacts
#   FILTER  criterion's benchmark filter (a regular expression), e.g. '^train/epoch_25k/4$';
#           both commits must have benchmarks of those names
#   ROUNDS  rounds (default 6)
#   MODE    concurrent (default): both binaries at once, one per core, the cores swapped every
#           round, so a slow spell slows both alike; alternated: one binary at a time on core 1
#
# Environment: MEASUREMENT_TIME (criterion's --measurement-time, default 5 s).
# Prints every round's medians and, per benchmark, the median, lowest and highest ratio.
# Needs git, cargo, taskset (util-linux) and python3; at least two cores for concurrent mode.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
if [ $# -lt 2 ]; then
  sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
rev="$1"; filter="$2"; rounds="${3:-6}"; mode="${4:-concurrent}"
mt="${MEASUREMENT_TIME:-5}"
case "$mode" in concurrent|alternated) ;; *) echo "MODE must be concurrent or alternated, not '$mode'" >&2; exit 2;; esac
case "$rounds" in ''|*[!0-9]*|0) echo "ROUNDS must be a positive whole number, not '$rounds'" >&2; exit 2;; esac
command -v taskset >/dev/null || { echo "taskset (util-linux) is needed to pin the binaries" >&2; exit 2; }
short="$(git rev-parse --short=10 "$rev^{commit}")"
old="$root/target/against/$short"
if [ ! -d "$old" ]; then
  mkdir -p "$root/target/against"
  git worktree add --detach "$old" "$short" >/dev/null
fi

# The bench executable of the tree in $1 (its own target folder).
build() {
  (cd "$1" && CARGO_TARGET_DIR="$1/target" cargo bench -p slk-benches --bench slk --no-run \
    --message-format=json 2>/dev/null) |
    grep -o '"executable":"[^"]*"' | tail -1 | sed 's/"executable":"\(.*\)"/\1/'
}
echo "building $short in $old and the working tree ..." >&2
old_bin="$(build "$old")"
new_bin="$(build "$root")"
[ -x "$old_bin" ] && [ -x "$new_bin" ] || { echo "a bench binary did not build" >&2; exit 1; }

log="$(mktemp)"
trap 'rm -f "$log" "$log".*' EXIT
# One binary's medians for round $1 as "round tag name seconds" lines, from criterion's output.
run() {
  local round="$1" tag="$2" core="$3" dir="$4" bin="$5"
  (cd "$dir" && taskset -c "$core" "$bin" --bench --warm-up-time 1 --measurement-time "$mt" "$filter" 2>&1) |
    awk -v r="$round" -v t="$tag" '
      /^[a-z_]+\/[^ ]+/ { name = $1 }
      /time:/ && !/%/ {
        sub(/.*\[/, ""); v = $3; u = $4
        s = (u == "ns") ? 1e-9 : (u == "µs" || u == "us") ? 1e-6 : (u == "ms") ? 1e-3 : 1
        printf "%s %s %s %.6e\n", r, t, name, v * s
      }'
}
for r in $(seq 1 "$rounds"); do
  if [ "$mode" = concurrent ]; then
    if [ $((r % 2)) = 1 ]; then co=0; cn=1; else co=1; cn=0; fi
    run "$r" old "$co" "$old" "$old_bin" > "$log.o" &
    run "$r" new "$cn" "$root" "$new_bin" > "$log.n" &
    wait
    cat "$log.o" "$log.n" >> "$log"
  else
    run "$r" old 1 "$old" "$old_bin" >> "$log"
    run "$r" new 1 "$root" "$new_bin" >> "$log"
  fi
  echo "round $r of $rounds done" >&2
done

python3 - "$log" "$short" "$mode" <<'EOF'
import statistics, sys
from collections import defaultdict
path, short, mode = sys.argv[1:]
t = defaultdict(dict)
for line in open(path):
    r, tag, name, s = line.split()
    t[name].setdefault(int(r), {})[tag] = float(s)
def fmt(s):
    for unit, f in (("s", 1), ("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9)):
        if s >= f:
            return f"{s / f:.4g} {unit}"
    return f"{s:.3g} s"
print(f"new (working tree) against {short}, {mode}, median of each round's criterion run")
for name, rounds in sorted(t.items()):
    pairs = [(v["old"], v["new"]) for _, v in sorted(rounds.items()) if "old" in v and "new" in v]
    if not pairs:
        continue
    ratios = [n / o for o, n in pairs]
    print(f"\n{name}")
    for i, ((o, n), q) in enumerate(zip(pairs, ratios), 1):
        print(f"  round {i}: old {fmt(o)}, new {fmt(n)}, ratio {q:.3f}")
    print(f"  ratio median {statistics.median(ratios):.3f} (lowest {min(ratios):.3f}, highest "
          f"{max(ratios):.3f}, {len(ratios)} rounds); old median {fmt(statistics.median(p[0] for p in pairs))},"
          f" new median {fmt(statistics.median(p[1] for p in pairs))}")
EOF
