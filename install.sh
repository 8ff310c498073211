#!/usr/bin/env bash
# Install rigcli and everything its tests need into the current Python environment.
# System package: open3d needs libusb-1.0 (installed with apt-get when missing and we are root).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0.so.0; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "install.sh: please install libusb-1.0-0 (e.g. sudo apt-get install libusb-1.0-0)" >&2
    exit 1
  fi
fi
# torch is pinned to 2.13.0, whose CPU wheel is what pip picks here (a plain `torch` pulls CUDA).
python -m pip install -q -e '.[test]'
