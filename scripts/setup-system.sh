#!/bin/sh
# Installs the Debian packages psta needs (offscreen OpenGL for MuJoCo rendering, headless
# Chromium for the HTML report test, a C++ compiler for the compiled MuJoCo loop, and the
# firmware toolchain: arm-none-eabi-gcc with newlib, QEMU for the Cortex-M4, newlib's source
# for the processor-in-the-loop host reference, SWIG for the Crazyflie firmware's Python
# bindings; git and make for the firmware's build in a writable copy, psta.crazyflie)
# when they are missing. Needs root or password-less sudo; otherwise it says what to install.
set -eu
PKGS="libegl1 libgl1-mesa-dri libosmesa6 chromium fonts-dejavu-core g++ gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm newlib-source swig git make"
missing=""
for p in $PKGS; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" = 0 ]; then SUDO=""; elif command -v sudo >/dev/null 2>&1; then SUDO="sudo -n"; else
    echo "setup-system: please install:$missing" >&2; exit 0
fi
echo "setup-system: installing$missing"
$SUDO apt-get update -qq || true
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends $missing
