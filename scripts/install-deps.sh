#!/usr/bin/env bash
# Install the Debian packages the build, the tests and the FEA check need (idempotent).
set -euo pipefail
pkgs=(build-essential libopenblas-dev libcmocka-dev libnifti-dev libcjson-dev zlib1g-dev
      libpng-dev libdcmtk-dev pkg-config calculix-ccx valgrind strace clang libclang-rt-14-dev openmpi-bin libopenmpi-dev)
missing=()
for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=; [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
