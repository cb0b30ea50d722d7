#!/usr/bin/env bash
# `make test` N times in a row on a fresh clone of HEAD while LOOPS busy-loop processes run beside it
# (issue 13: no test may depend on an idle machine). Prints one line per run and exits non-zero on the
# first failure. Each run is a new clone, so every run sets itself up as CI does; each run's full output
# (with pytest's slowest tests) is kept in out/busy_test/run<N>.log.
#
#     bash bench/busy_test.sh            # 3 runs, 2 busy loops
#     bash bench/busy_test.sh 1 2        # one run
set -euo pipefail
runs=${1:-3}
loops=${2:-2}
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
logs="$root/out/busy_test"
mkdir -p "$logs"
busy=()
stop_busy() { for p in "${busy[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap 'stop_busy; rm -rf "$work"' EXIT
for ((i = 0; i < loops; i++)); do
    python3 -c 'while True: pass' &
    busy+=($!)
done
echo "commit $(git -C "$root" rev-parse --short HEAD), $runs runs, $loops busy loops (pids ${busy[*]}), $(nproc) cores"
for ((r = 1; r <= runs; r++)); do
    git clone -q "$root" "$work/run$r"
    t0=$(date +%s)
    if (cd "$work/run$r" && make test > "$logs/run$r.log" 2>&1); then code=0; else code=$?; fi
    summary=$(grep -E "^=+ .*(passed|failed).* in " "$logs/run$r.log" | tail -1 || true)
    echo "run $r: exit $code, $(( $(date +%s) - t0 )) s wall: ${summary:-no pytest summary}"
    if [ "$code" -ne 0 ]; then
        grep -E "^(FAILED|ERROR) " "$logs/run$r.log" || tail -30 "$logs/run$r.log"
        exit "$code"
    fi
    rm -rf "$work/run$r"
done
