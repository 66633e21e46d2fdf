#!/usr/bin/env bash
# The evaluation stage of one prepared run, timed for several pipeline binaries in
# interleaved rounds, on the same models: the before/after figure of a simulator or
# projection change (issue 18 item 3).
#
#   benches/evaluation_ab.sh RUN ROUNDS NAME=BINARY [NAME=BINARY ...] [-- FLAGS]
#
# RUN is a folder made by `pipeline FLAGS --out RUN --prepare` (the stages before the
# evaluation), FLAGS the same flags (for example `--trials 20`). Each round runs every
# binary once: it deletes RUN's evaluation outputs, runs `BINARY FLAGS --out RUN` (which
# reuses the stages before the evaluation) and prints the evaluation stage's time, the
# load average and the process's user, system and wall seconds. Each binary's last
# results.csv is kept as RUN.NAME.results.csv, and at the end every two binaries' results are
# compared in every column but t_gen_s (wall-clock). A binary of an
# older commit works as long as it reads RUN's files.
set -euo pipefail

if [ $# -lt 3 ]; then
    sed -n '6,15p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
run=$1
rounds=$2
shift 2
binaries=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do
    binaries+=("$1")
    shift
done
[ "${1:-}" = "--" ] && shift
flags=("$@")
[ -d "$run" ] || { echo "no prepared run folder $run (make it with pipeline ${flags[*]} --out $run --prepare)" >&2; exit 1; }
for b in "${binaries[@]}"; do
    name=${b%%=*}
    bin=${b#*=}
    [ "$name" != "$b" ] && [ -x "$bin" ] || { echo "expected NAME=BINARY with an executable binary, got '$b'" >&2; exit 1; }
done

for round in $(seq "$rounds"); do
    for b in "${binaries[@]}"; do
        name=${b%%=*}
        bin=${b#*=}
        rm -rf "$run/evaluation" "$run/results.csv" "$run/report.md"
        log="$run.$name.log"
        load=$(cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo '?')
        TIMEFORMAT='%U %S %R'
        times=$( { time "$bin" "${flags[@]}" --out "$run" > "$log" 2>&1; } 2>&1 ) \
            || { echo "$name failed, see $log" >&2; exit 1; }
        # `|| true`: a binary that words its stage line otherwise prints "?", not nothing.
        eval_s=$(grep -E '^   evaluate methods[^:]*: [0-9.]+ s' "$log" | sed -E 's/.*: ([0-9.]+) s.*/\1/' || true)
        cp "$run/results.csv" "$run.$name.results.csv"
        printf 'round %s  %-10s evaluation %7s s   load %s   user/sys/wall %s s\n' \
            "$round" "$name" "${eval_s:-?}" "$load" "$times"
    done
done

# Every column but the wall-clock t_gen_s, so that two binaries with the same physics
# compare equal (python's csv: method names hold quoted commas).
without_timing() {
    python3 -c '
import csv, sys
rows = list(csv.reader(open(sys.argv[1])))
skip = rows[0].index("t_gen_s")
for row in rows:
    print(",".join(v for i, v in enumerate(row) if i != skip))
' "$1"
}
# Every pair of binaries, so that with an old binary first (whose physics may differ) the
# newer ones are still compared with each other. Tables go through files: cmp stops at
# the first difference, which would break a pipe under python.
names=()
for b in "${binaries[@]}"; do
    name=${b%%=*}
    names+=("$name")
    without_timing "$run.$name.results.csv" > "$run.$name.results-untimed.csv"
done
for ((i = 0; i < ${#names[@]}; i++)); do
    for ((j = i + 1; j < ${#names[@]}; j++)); do
        a="$run.${names[i]}.results-untimed.csv"
        b="$run.${names[j]}.results-untimed.csv"
        if cmp -s "$a" "$b"; then
            echo "results: ${names[j]} = ${names[i]} in every column but t_gen_s"
        else
            echo "results: ${names[j]} differs from ${names[i]} in $(diff "$a" "$b" | grep -c '^>' || true) rows"
        fi
    done
done
