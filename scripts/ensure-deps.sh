#!/usr/bin/env bash
# Makes sure the system libraries clogsim builds against are present: libhdf5 (headers and
# library, for the hdf5-metno crate) and pkg-config. Installs them with apt on Debian/Ubuntu
# when missing; elsewhere says exactly what to install.
set -euo pipefail

have_hdf5() {
  [ -f /usr/include/hdf5/serial/hdf5.h ] || [ -f /usr/include/hdf5.h ] || pkg-config --exists hdf5 2>/dev/null
}

if have_hdf5 && command -v pkg-config >/dev/null 2>&1; then
  exit 0
fi

echo "clogsim: libhdf5-dev and pkg-config are needed to build; installing them with apt" >&2
if command -v apt-get >/dev/null 2>&1; then
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
      echo "clogsim: not root and no sudo: run as root: apt-get install -y libhdf5-dev pkg-config" >&2
      exit 1
    fi
  fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libhdf5-dev pkg-config >/dev/null
  have_hdf5 || { echo "clogsim: libhdf5-dev installed but hdf5.h still not found" >&2; exit 1; }
else
  cat >&2 <<'MSG'
clogsim: HDF5 development files not found and apt-get is not available. Install them:
  Fedora/RHEL:  dnf install hdf5-devel pkgconf-pkg-config
  Arch:         pacman -S hdf5 pkgconf
  macOS:        brew install hdf5 pkg-config   (then export HDF5_DIR="$(brew --prefix hdf5)")
  other:        HDF5 1.10–1.14 from https://www.hdfgroup.org, and set HDF5_DIR to its prefix
MSG
  exit 1
fi
