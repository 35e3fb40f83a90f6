#!/usr/bin/env bash
# Installs every Debian 12 package mvis needs to build, test, run the demo
# and the benchmarks. Idempotent: does nothing when all are present.
set -euo pipefail

PACKAGES=(
  # toolchain
  g++ cmake ninja-build pkg-config ccache make
  # libFuzzer targets (tools/fuzz.sh, the fuzz preset)
  clang libclang-rt-14-dev
  # libraries (see README, "Dependencies")
  libhdf5-dev libtbb-dev libfmt-dev libcli11-dev libtomlplusplus-dev
  zlib1g-dev libdeflate-dev libpng-dev libopenexr-dev libosmesa6-dev libgtest-dev gemmi-dev tao-pegtl-dev libcgal-dev libgmp-dev libmpfr-dev libopenvdb-dev libopenmpi-dev openmpi-bin
  # test oracles and benchmark helpers
  python3 python3-numpy python3-matplotlib python3-ase python3-h5py python3-vtk9 python3-openvdb python3-pymatgen time lammps xvfb
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

echo "setup-deps: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
