#!/usr/bin/env bash
# Set-up for a fresh Debian 12 machine, as root: installs what is missing,
# prefers OpenBLAS over ATLAS, configures and builds into build/.
# Extra CMake arguments pass through, e.g. -DTorch_DIR=/opt/libtorch/share/cmake/Torch.
set -euo pipefail
cd "$(dirname "$0")/.."

pkgs=(build-essential cmake ninja-build pkg-config ccache git
  libtorch-dev libeigen3-dev libopencv-dev libceres-dev libzmq3-dev cppzmq-dev
  libsqlite3-dev sqlite3 libspdlog-dev googletest libgtest-dev libgmock-dev
  nlohmann-json3-dev libcli11-dev libcpp-httplib-dev libssl-dev
  libopenblas0 libopenblas-dev libnanoflann-dev libprotobuf-dev protobuf-compiler
  python3 python3-torch python3-yaml clang-14 libclang-rt-14-dev
  prometheus-cpp-dev chromium)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  if [[ $(id -u) -ne 0 ]]; then echo "setup: run as root to install packages" >&2; exit 2; fi
  apt-get update -q
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}"
fi

# Ceres pulls in ATLAS; torch kernels run about 2x faster on OpenBLAS.
arch=$(dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || echo x86_64-linux-gnu)
for lib in libblas.so.3 liblapack.so.3; do
  target=/usr/lib/$arch/openblas-pthread/$lib
  if [[ -e $target ]] && [[ $(id -u) -eq 0 ]]; then
    update-alternatives --set "$lib-$arch" "$target" >/dev/null 2>&1 || true
  fi
done

# ccache: paths relative to the checkout and no build-folder hashing, so any
# clone or build folder on this machine shares hits; PCH users need the sloppiness.
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$PWD}
export CCACHE_NOHASHDIR=1
export CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime
jobs=${FLEETCAL_BUILD_JOBS:-$(nproc)}
build=${FLEETCAL_BUILD_DIR:-build}
if [[ ! -f $build/build.ninja ]]; then
  cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo "$@"
elif (($#)); then
  cmake -S . -B "$build" "$@"
fi
cmake --build "$build" -j "$jobs"
