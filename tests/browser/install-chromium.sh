#!/usr/bin/env bash
# Install Debian's Chromium for the browser tests (tests/browser), when it is missing.
# Playwright drives this system browser; it never downloads browsers of its own. A font
# comes too, so that screenshots of a bare image have text.
#   bash tests/browser/install-chromium.sh        (as root, or with sudo available)
# CHROMIUM overrides the binary looked for (default: /usr/bin/chromium).
set -euo pipefail
CHROMIUM="${CHROMIUM:-/usr/bin/chromium}"
if [ -x "$CHROMIUM" ]; then
  "$CHROMIUM" --version 2>/dev/null || true
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "no $CHROMIUM and no apt-get: install Chromium and set CHROMIUM=/path/to/it" >&2
  exit 1
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends chromium fonts-dejavu-core
"$CHROMIUM" --version 2>/dev/null || true
