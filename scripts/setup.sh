#!/usr/bin/env bash
# ScanForge set-up for a fresh Debian 12 machine (run as root, or with sudo available).
#   scripts/setup.sh deps      install the build dependencies that are missing
#   scripts/setup.sh checkers  install the independent mesh checkers used by the tests
#   scripts/setup.sh sanitizers  install clang and its runtimes (libFuzzer, ASan, UBSan) for
#                                scripts/fuzz.sh; g++'s own ASan/UBSan/TSan come with g++
#   scripts/setup.sh tbb-source  make Debian's oneTBB source package fetchable (`apt-get source
#                                onetbb`): adds a deb-src entry for this release's main archive
#                                (/etc/apt/sources.list.d/scanforge-deb-src.sources) if none
#                                exists, and dpkg-dev; scripts/sanitize.sh tsan builds it with TSan
#   scripts/setup.sh build     configure and build into build/ (Release)
# Every package comes from Debian's own archive; nothing is downloaded at build or run time.
set -euo pipefail
cd "$(dirname "$0")/.."

BUILD_PKGS=(cmake ninja-build g++ pkg-config libpng-dev libjpeg62-turbo-dev libopenexr-dev nlohmann-json3-dev libcli11-dev
            libfmt-dev libtbb-dev libgtest-dev)
CHECKER_PKGS=(admesh prusa-slicer meshlab xvfb xauth f3d)
SANITIZER_PKGS=(clang libclang-rt-dev libasan8 libubsan1 libtsan2 util-linux)
TBB_SOURCE_PKGS=(dpkg-dev xz-utils)

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi

# Whether Debian's onetbb source package is listed. apt-cache's output is captured before it is
# searched: under pipefail, `apt-cache | grep -q` fails at random (SIGPIPE when grep exits early).
onetbb_source_listed() {
  local listing
  listing=$(apt-cache showsrc onetbb 2>/dev/null || true)
  grep -q '^Package: onetbb' <<<"$listing"
}

install_missing() {
  local missing=()
  for p in "$@"; do
    [[ "$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)" == *"install ok installed"* ]] || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing ${missing[*]}"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  fi
}

tbb_source() {
  install_missing "${TBB_SOURCE_PKGS[@]}"
  if onetbb_source_listed; then return; fi
  local codename
  codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
  echo "setup: adding a deb-src entry for Debian $codename (oneTBB's source package, for the TSan stage)"
  $SUDO tee /etc/apt/sources.list.d/scanforge-deb-src.sources >/dev/null <<EOF_SRC
Types: deb-src
URIs: http://deb.debian.org/debian
Suites: $codename
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF_SRC
  $SUDO apt-get update -qq
  onetbb_source_listed ||
    { echo "setup: Debian's onetbb source package is still not listed after apt-get update" >&2; exit 1; }
}

build() {
  local dir=${BUILD_DIR:-build}
  cmake -S . -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=Release ${CMAKE_ARGS:-} >/dev/null
  cmake --build "$dir" -j"$(nproc)"
}

for step in "$@"; do
  case "$step" in
    deps) install_missing "${BUILD_PKGS[@]}" ;;
    checkers) install_missing "${CHECKER_PKGS[@]}" ;;
    sanitizers) install_missing "${SANITIZER_PKGS[@]}" ;;
    tbb-source) tbb_source ;;
    build) build ;;
    *) echo "setup: unknown step $step (deps, checkers, sanitizers, tbb-source, build)" >&2; exit 2 ;;
  esac
done
