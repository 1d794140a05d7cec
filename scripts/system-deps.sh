#!/usr/bin/env bash
# System packages the project needs beyond Python: Qt's runtime libraries for the GUI
# (offscreen too), Qt's xcb platform plugin's libraries for a real X11 desktop (the
# plugin's and its GLX/EGL integrations' NEEDED entries, from readelf -d), Xvfb and
# ImageMagick's `import` for the test that starts the GUI on a real X server and
# screenshots it, poppler for reading certificates back in tests, mbpoll as an
# independent Modbus client, gcc (and libc headers) to compile the certificate's C
# header in tests, PostgreSQL's server (the tests start a throwaway cluster of it:
# tests/pg_cluster.py). Installs what is missing when run as root; otherwise says what to
# install.
set -euo pipefail
pkgs=(libegl1 libgl1 libxkbcommon0 libfontconfig1 libdbus-1-3 libglib2.0-0 poppler-utils mbpoll gcc libc6-dev
      libx11-6 libx11-xcb1 libxcb1 libxcb-cursor0 libxcb-glx0 libxcb-icccm4 libxcb-image0
      libxcb-keysyms1 libxcb-randr0 libxcb-render0 libxcb-render-util0 libxcb-shape0
      libxcb-shm0 libxcb-sync1 libxcb-util1 libxcb-xfixes0 libxcb-xkb1 libxkbcommon-x11-0
      xvfb imagemagick postgresql)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  echo "missing system packages: ${missing[*]}" >&2
  echo "install them with: sudo apt-get install ${missing[*]}" >&2
  exit 1
fi
