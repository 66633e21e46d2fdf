#!/usr/bin/env bash
# The GPU suite: one command for the first machine with a hardware GPU.
#
#   bash benches/gpu_suite.sh            # hardware GPU (XEMBODY_DEVICE=gpu), full sizes
#   bash benches/gpu_suite.sh --shrink   # any adapter, lavapipe included, small sizes
#
# Prints the adapter; runs the kernel tests on it (XEMBODY_REQUIRE_GPU=1, so a missing
# adapter fails instead of skipping); then the figures of benches/gpu_suite.rs: matmul
# GFLOP/s at 1024, 2048 and 4096 and on the CycleVAE and behavior shapes against the
# adapter's fp32 peak, fused attention forward and backward at time 128 and 1024, one
# CycleVAE and one behavior training step beside 2 CPU threads, and the generation of
# 1,000 demonstrations. Builds first (not counted in the suite's time); the suite itself
# is meant to finish within 8 minutes on an H100-class GPU, and is stopped at 9.
set -euo pipefail
cd "$(dirname "$0")/.."

shrink=""
device=gpu
if [[ "${1:-}" == "--shrink" ]]; then
    shrink="--shrink"
    device=gpu-soft
elif [[ -n "${1:-}" ]]; then
    echo "usage: bash benches/gpu_suite.sh [--shrink]" >&2
    exit 2
fi
export XEMBODY_DEVICE=$device XEMBODY_REQUIRE_GPU=1

echo "== build"
cargo build --release --quiet --test kernels --bench gpu_suite

start=$(date +%s)
echo "== kernel tests on the adapter (XEMBODY_DEVICE=$device XEMBODY_REQUIRE_GPU=1)"
log=$(mktemp)
status=0
timeout 300 cargo test --release --test kernels -- --show-output >"$log" 2>&1 || status=$?
grep -E "cases on|^test result|FAILED|gpu attention:" "$log" || true
if [[ $status != 0 ]]; then
    echo "kernel tests FAILED on the adapter (status $status):"
    tail -40 "$log"
    exit 1
fi

echo "== figures"
timeout $((540 - ($(date +%s) - start))) cargo bench --quiet --bench gpu_suite -- $shrink
echo "== suite: $(( $(date +%s) - start )) s (build excluded)"
