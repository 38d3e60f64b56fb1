#!/usr/bin/env bash
# Installs Debian's Chromium for the viewer's browser tests (Playwright drives
# /usr/bin/chromium; its own browser download is not used). Quick when present.
set -euo pipefail
if [ -x /usr/bin/chromium ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
  echo "setup-browser: install chromium yourself (apt-get install chromium); browser tests will skip" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends chromium >/dev/null
echo "setup-browser: $(/usr/bin/chromium --version)"
