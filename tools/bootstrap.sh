#!/usr/bin/env bash
# Set-up and entry point for a fresh Debian 12 machine:
#   bash tools/bootstrap.sh demo   install what is needed, build, run the main job
#   bash tools/bootstrap.sh test   install what is needed, build, run every test (what CI runs)
# Safe to re-run: it installs only missing packages and rebuilds incrementally.
set -euo pipefail
cd "$(dirname "$0")/.."

mode=${1:-}
case "$mode" in
  demo | test | deps) ;;
  *)
    echo "usage: bash tools/bootstrap.sh demo|test|deps" >&2
    exit 2
    ;;
esac

# Debian packages, and why each is here: docs/DEPENDENCIES.md.
packages=(
  cmake ninja-build g++ pkg-config
  libcli11-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  clang libclang-rt-14-dev clang-format
  python3 python3-serial
  libmujoco-dev libqhull-dev
  libegl-dev libgl-dev libegl-mesa0 libgl1-mesa-dri libosmesa6-dev
  libopencv-dev
  libeigen3-dev liborocos-kdl-dev
  libhdf5-dev python3-h5py libssl-dev
  liblcm-dev liblcm-bin
  libtorch-dev libgloo-dev libopenblas0-openmp python3-torch python3-numpy
  slurm-wlm munge
  libboost1.81-dev libqrencode-dev libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev
  libgstreamer-plugins-bad1.0-dev gstreamer1.0-plugins-base gstreamer1.0-plugins-good
  gstreamer1.0-plugins-bad gstreamer1.0-plugins-ugly gstreamer1.0-nice libnice-dev
  thrift-compiler libthrift-dev libzstd-dev libsnappy-dev
  libavformat-dev libavcodec-dev libavutil-dev libswscale-dev
)
# The browser the headset page is tested in, and ffprobe (the LeRobot export's videos checked by
# FFmpeg's own tool): tests only.
[ "$mode" != demo ] && packages+=(chromium ffmpeg)

install_packages() {
  local missing=()
  for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  echo "== installing: ${missing[*]}"
  local sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
}

jobs=$(nproc)
configure() {  # dir, extra cmake args...
  local dir=$1
  shift
  cmake -S . -B "$dir" -G Ninja -DAVALOHA_WERROR=ON "$@" >/dev/null
}

install_packages
# The browser test's npm packages (playwright-core drives Debian's chromium, IWER emulates a
# Quest): test time only, pinned by tests/browser/package-lock.json, no browser download.
if [ "$mode" != demo ]; then
  if ! command -v npm >/dev/null; then
    sudo_=""
    [ "$(id -u)" -ne 0 ] && sudo_="sudo"
    DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -q --no-install-recommends nodejs npm
  fi
  [ -d tests/browser/node_modules/playwright-core ] ||
    (cd tests/browser && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --no-audit --no-fund >/dev/null)
  # Independent Parquet implementations (hyparquet, DuckDB) for the Parquet library's tests,
  # pinned likewise; installed again when package.json names one that is not there. `npm install
  # --no-save`, not `npm ci`: DuckDB's bindings are one optional package per platform, and the
  # lock can only record those the registry serves (linux-x64 here), which `npm ci` refuses as
  # out of sync. `npm install` still takes every version the lock pins and never rewrites it.
  [ -d tests/parquet/node_modules/hyparquet ] && [ -d tests/parquet/node_modules/@duckdb/node-api ] ||
    (cd tests/parquet && npm install --no-save --no-audit --no-fund >/dev/null)
fi
[ "$mode" = deps ] && exit 0

if [ "$mode" = demo ]; then
  configure build
  ninja -C build -j "$jobs" avaloha avaloha-firmware-sim
  exec build/bin/avaloha demo --out out/demo
fi

# test: formatting and layering, then the normal build, the sanitizer build and the fuzzers.
start=$(date +%s)
echo "== format and layering checks"
mapfile -t sources < <(git ls-files '*.cpp' '*.hpp')
clang-format --dry-run --Werror "${sources[@]}"
bash tools/check_layering.sh

echo "== build (RelWithDebInfo, warnings are errors)"
configure build
ninja -C build -j "$jobs"
echo "== tests"
ctest --test-dir build -j "$jobs" --output-on-failure --timeout 300 | tee build/ctest.log

echo "== AddressSanitizer + UndefinedBehaviorSanitizer: protocol, hal, firmware-sim, kinematics, bus tests"
# -O1 (CMakeLists.txt says why). No MuJoCo here, so the kinematic chains come from the build above.
configure build-asan -DAVALOHA_SANITIZE=ON -DAVALOHA_BENCH=OFF -DAVALOHA_SIM=OFF -DAVALOHA_ACT=OFF \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DAVALOHA_KIN_CHAINS="$PWD/build/host/generated/kin_chains.cpp"
ninja -C build-asan -j "$jobs"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
  ctest --test-dir build-asan -j "$jobs" --output-on-failure --timeout 300 | tee build-asan/ctest.log

fuzz_targets=(status_parser fwsim_chain fwsim_commands calibration safetensors lerobot_config
  episode_reader run_config browser_messages parquet)
echo "== libFuzzer, ${AVALOHA_FUZZ_SECONDS:=20} s per target, ${#fuzz_targets[@]} targets"
CXX=clang++ configure build-fuzz -DAVALOHA_FUZZ=ON -DAVALOHA_TOOLS=OFF -DAVALOHA_BENCH=OFF -DAVALOHA_SIM=OFF \
  -DAVALOHA_ACT=OFF
ninja -C build-fuzz -j "$jobs" "${fuzz_targets[@]/#/fuzz_}"
for target in "${fuzz_targets[@]}"; do
  work=$(mktemp -d)
  cp tests/fuzz/corpus/$target/* "$work"/
  # New inputs go to a scratch copy; a crash fails the run and leaves its input in build-fuzz/.
  log=build-fuzz/fuzz_$target.log
  if ! build-fuzz/tests/fuzz/fuzz_$target -max_total_time="$AVALOHA_FUZZ_SECONDS" \
    -print_final_stats=1 -artifact_prefix=build-fuzz/ "$work" >"$log" 2>&1; then
    tail -n 40 "$log"
    echo "fuzz_$target found a failure; the input is in build-fuzz/ (see $log)"
    exit 1
  fi
  grep -E '^(Done |stat::number_of_executed_units)' "$log" | sed "s/^/fuzz_$target: /"
  rm -rf "$work"
done
count() { grep -oE 'tests failed out of [0-9]+' "$1" | grep -oE '[0-9]+$'; }
total=$(($(count build/ctest.log) + $(count build-asan/ctest.log) + ${#fuzz_targets[@]}))
echo "== done in $(($(date +%s) - start)) s: tests, sanitizer tests and ${#fuzz_targets[@]} fuzz targets"
echo "all: $total passed, 0 failed"
