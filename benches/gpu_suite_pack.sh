#!/usr/bin/env bash
# Packs the GPU suite's programs, the kernel tests (kernels-tests/), the figures
# (benches/gpu_suite.rs) and the tile sweep (benches/gpu_matmul.rs), built in release and
# stripped, into one folder that runs on a machine with no Rust toolchain, such as a lent
# GPU machine:
#
#   bash benches/gpu_suite_pack.sh [DIR] [--loaders]
#   bash benches/gpu_suite.sh --prebuilt DIR      # there, from the repository root
#
# DIR defaults to .gpu-suite (ignored by git, so it travels only when named). It holds
# `kernels`, `gpu_suite`, `gpu_matmul` and BUILD (commit, toolchain, date). With
# --loaders it also holds, under debs/, the Vulkan loader and glvnd packages (`apt-get
# download`), for a machine that has the NVIDIA driver but no libvulkan.so.1;
# gpu_suite.sh unpacks them there only when no loader is found. The folder is built beside DIR and moved into place
# at the end, so an interrupted pack leaves the old one whole.
set -euo pipefail
cd "$(dirname "$0")/.."

usage() {
    echo "usage: bash benches/gpu_suite_pack.sh [DIR] [--loaders]" >&2
    exit 2
}

dir=.gpu-suite
loaders=0
dir_given=0
for arg in "$@"; do
    case "$arg" in
    --loaders) loaders=1 ;;
    -*) usage ;;
    *)
        [[ $dir_given == 0 ]] || usage
        dir="$arg"
        dir_given=1
        ;;
    esac
done

# What one device call may carry beside the repository's files (64 MiB in all; the
# tracked files are about 5 MiB).
limit_bytes=$((56 * 1024 * 1024))

if ! command -v strip >/dev/null; then
    echo "gpu_suite_pack: strip (binutils) is not installed; it cuts the binaries to a size" \
        "a device call can carry" >&2
    exit 1
fi

partial="$dir.partial"
rm -rf "$partial"
mkdir -p "$partial"

# cargo prints each built artifact's path as JSON on stdout; the binaries are named
# <target>-<hash> under target/release/deps.
executables=$(cargo build --release --quiet --test kernels --bench gpu_suite --bench gpu_matmul \
    --message-format=json-render-diagnostics | grep -o '"executable":"[^"]*"' |
    sed 's/^"executable":"//; s/"$//')
for name in kernels gpu_suite gpu_matmul; do
    path=$(grep -E "/deps/${name}-[0-9a-f]+$" <<<"$executables" || true)
    if [[ $(wc -l <<<"$path") != 1 || -z "$path" ]]; then
        echo "gpu_suite_pack: cargo reported no single '$name' binary; it reported:" >&2
        echo "$executables" >&2
        exit 1
    fi
    # Debug info is most of a release binary here (about 180 MB of 190); panics still
    # name their file and line without it.
    strip --strip-debug -o "$partial/$name" "$path"
done

if [[ $loaders == 1 ]]; then
    mkdir -p "$partial/debs"
    # The loader wgpu opens (libvulkan.so.1) and the glvnd libraries NVIDIA's driver
    # libraries link against; the device tool's notes name this set.
    if ! (cd "$partial/debs" && apt-get download -q -o APT::Sandbox::User=root \
        libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2 >/dev/null); then
        echo "gpu_suite_pack: apt-get download of the Vulkan loader packages failed" >&2
        exit 1
    fi
fi

{
    echo "commit: $(git rev-parse --short HEAD 2>/dev/null || echo unknown)$(
        git diff --quiet HEAD 2>/dev/null || echo ' (with uncommitted changes)'
    )"
    echo "built: $(date -u +%Y-%m-%dT%H:%M:%SZ) on $(uname -m), $(rustc --version)"
} >"$partial/BUILD"

bytes=$(du -sb "$partial" | cut -f1)
if ((bytes > limit_bytes)); then
    echo "gpu_suite_pack: $partial is $((bytes / 1024 / 1024)) MiB, over the" \
        "$((limit_bytes / 1024 / 1024)) MiB a device call can carry beside the tree" >&2
    exit 1
fi

rm -rf "$dir"
mv "$partial" "$dir"
echo "gpu_suite_pack: $dir ($((bytes / 1024 / 1024)) MiB): $(ls "$dir" | tr '\n' ' ')"
