#!/usr/bin/env bash
# Installs the Debian packages the firmware build and tests need (avr-gcc, Arduino core,
# simavr, clang for libFuzzer; chromium + its driver for the dashboard's browser test). Skips
# apt when everything is already there.
set -euo pipefail
pkgs=(gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev clang libclang-rt-14-dev avrdude chromium chromium-driver)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "system packages: all present"
  exit 0
fi
echo "system packages: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "need root (or sudo) to apt-get install: ${missing[*]}" >&2; exit 1; }
  SUDO=sudo
fi
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
