#!/usr/bin/env bash
# Time two source trees against each other with benchmarks/regression.py, alternating runs so that
# drift of the machine falls on both; print each figure's median per tree and new/base ratio.
#   benchmarks/regression.sh BASE_TREE NEW_TREE [ROUNDS] [regression.py options...]
# Results: $OUT/regression_runs.jsonl (one JSON line per run) and $OUT/regression_summary.txt.
set -uo pipefail
base=$1 new=$2 rounds=${3:-3}
shift 3 2>/dev/null || shift $#
here=$(cd "$(dirname "$0")" && pwd)
OUT=${OUT:-bench_out}
mkdir -p "$OUT"
runs="$OUT/regression_runs.jsonl"
: > "$runs"
# BUDGET_S: stop starting runs (and cut the one under way) so the summary is still printed within it.
budget=${BUDGET_S:-86400} start=$SECONDS
for round in $(seq "$rounds"); do
  for which in base new; do
    tree=$base; [ "$which" = new ] && tree=$new
    left=$((budget - (SECONDS - start) - 15))
    if [ "$left" -lt 30 ]; then echo "round $round $which: skipped, out of budget" >&2; continue; fi
    (cd /tmp && timeout "$left" python3 "$here/regression.py" --tree "$tree" --label "$which" "$@") \
      2>>"$OUT/regression_stderr.txt" | tee -a "$OUT/regression_log.txt" | sed -n 's/^JSON //p' >> "$runs"
    echo "round $round $which: rc ${PIPESTATUS[0]} at $((SECONDS - start)) s" >&2
  done
done
python3 - "$runs" <<'PY' | tee "$OUT/regression_summary.txt"
import json, statistics, sys
runs = [json.loads(line) for line in open(sys.argv[1]) if line.strip()]
by = {}
for run in runs:
    for name, values in run.items():
        if isinstance(values, dict):
            for metric, value in values.items():
                if metric != "spread_pct":
                    by.setdefault((name, metric), {}).setdefault(run["label"], []).append(value)
print(f"device {runs[0]['device']}, warp {runs[0]['warp']}, {len(runs)} runs")
print(f"{'figure':<28} {'metric':<26} {'base':>10} {'new':>10} {'new/base':>9}  (median over runs; min..max)")
for (name, metric), per in by.items():
    base, new = per.get("base", []), per.get("new", [])
    if not base or not new:
        continue
    b, n = statistics.median(base), statistics.median(new)
    print(f"{name:<28} {metric:<26} {b:>10.4g} {n:>10.4g} {n / b:>9.3f}  "
          f"base {min(base):.4g}..{max(base):.4g}, new {min(new):.4g}..{max(new):.4g}")
PY
