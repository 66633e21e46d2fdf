#!/usr/bin/env bash
# Training-step time of xembody's CPU path against the PyTorch reference of the same
# model (benches/pytorch_reference.py), both on 2 threads of this machine, interleaved
# round by round so a change in the machine's load hits both; prints the medians and
# the ratio PyTorch / xembody (above 1: xembody is faster).
#
# usage: benches/compare_pytorch.sh [rounds]   (PYTHON: an interpreter with torch)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-5}
python=${PYTHON:-python3}
"$python" -c "import torch" 2>/dev/null || {
  echo "no torch for $python (set PYTHON to an interpreter with torch installed)" >&2
  exit 1
}
# The bench executable's path (cargo's build messages and errors stay on stderr).
bench_bin() {
  cargo bench --bench "$1" --no-run --message-format=json |
    "$python" -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == sys.argv[1]:
        print(m["executable"])' "$1"
}
cyclevae=$(bench_bin cyclevae_step)
behavior=$(bench_bin behavior)
[ -x "$cyclevae" ] && [ -x "$behavior" ] || {
  echo "bench executables not found (cyclevae_step: '$cyclevae', behavior: '$behavior')" >&2
  exit 1
}
median() { tr ' ' '\n' | grep . | sort -g | awk '{v[NR]=$1} END {print v[int((NR+1)/2)]}'; }
ours_ms() { grep -oE "$1" | grep -oE '^[0-9.]+'; }
torch_ms() { "$python" benches/pytorch_reference.py "$1" --threads 2 | grep -oE 'median [0-9.]+' | grep -oE '[0-9.]+'; }
cv_ours=() cv_torch=() bt_ours=() bt_torch=()
for round in $(seq "$rounds"); do
  cv_ours+=("$(XEMBODY_BENCH_DEVICES=cpu XEMBODY_BENCH_THREADS=2 "$cyclevae" | ours_ms '[0-9.]+ ms \(')")
  cv_torch+=("$(torch_ms cyclevae)")
  bt_ours+=("$(XEMBODY_BENCH_DEVICES=cpu "$behavior" --train-only | ours_ms '[0-9.]+ ms wall')")
  bt_torch+=("$(torch_ms behavior)")
  echo "round $round: cyclevae ${cv_ours[-1]} ms (pytorch ${cv_torch[-1]}), behavior ${bt_ours[-1]} ms (pytorch ${bt_torch[-1]})"
done
report() {
  awk -v n="$1" -v o="$(median <<<"$2")" -v t="$(median <<<"$3")" -v r="$rounds" 'BEGIN {
    printf "%s: xembody %.1f ms, pytorch %.1f ms (medians of %d rounds, 2 threads): pytorch/xembody %.2f\n", n, o, t, r, t / o }'
}
report "cyclevae step, batch 128+128" "${cv_ours[*]}" "${cv_torch[*]}"
report "behavior step, batch 64x127" "${bt_ours[*]}" "${bt_torch[*]}"
echo "device: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(nproc) CPUs; $("$python" -c 'import torch; print("torch", torch.__version__)')"
