#!/usr/bin/env bash
# `make lock`: re-resolve every lock of the project from pyproject.toml with pip-tools.
#
#   dev     requirements-dev.txt: the SDK + serve, train, dev, tools extras, build requirements,
#           pip (make test, CI)
#   serve   requirements.txt: the SDK + serve, tools extras, build requirements, pip (make serve,
#           the container)
#   client  requirements-client.txt: the SDK alone (the base dependencies)
#
# Each lock pins every package to one version with its sha256 hashes, for CPython 3.11 on
# Linux x86_64 (the platform of CI and of the container image). serve and client are resolved
# with requirements-dev.txt as a constraint, so a package has one version in every lock. torch
# resolves to the CPU build (2.13.0+cpu): pip must see it, through its own configuration or
# PIP_EXTRA_INDEX_URL (docs/installing.md).
set -euo pipefail
cd "$(dirname "$0")/.."
TOOLS=${LOCK_VENV:-build/lock-venv}
PIP_TOOLS_VERSION=7.7.0
PIP_VERSION=26.3.1

if [ ! -x "$TOOLS/bin/pip-compile" ]; then
  python3 -m venv "$TOOLS"
  "$TOOLS/bin/pip" install -q "pip==$PIP_VERSION"
  "$TOOLS/bin/pip" install -q "pip-tools==$PIP_TOOLS_VERSION"
fi

IN=$(mktemp -d)
trap 'rm -rf "$IN"' EXIT
compile() {  # compile NAME [pip-compile options...]
  local name=$1
  shift
  local file
  file=$(python3 install/inputs.py --file "$name")
  python3 install/inputs.py "$name" >"$IN/$name.in"
  # --upgrade: every lock is a fresh resolution, never a patch of the old file.
  "$TOOLS/bin/pip-compile" -q --upgrade --generate-hashes --allow-unsafe --strip-extras \
    --no-emit-find-links --no-emit-index-url --no-annotate --no-header \
    --output-file="$file" "$@" "$IN/$name.in"
  { printf '# Locked by `make lock` (install/lock.sh) from pyproject.toml: do not edit.\n'
    cat "$file"; } >"$IN/$name.txt"
  mv "$IN/$name.txt" "$file"
}

# `lock.sh` alone re-resolves all three; `lock.sh serve client` only those (requirements-dev.txt must be current).
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(dev serve client)
for name in "${names[@]}"; do
  case $name in
    dev) compile dev ;;
    serve | client) compile "$name" -c requirements-dev.txt ;;
    *) echo "lock.sh: no lock named $name" >&2; exit 2 ;;
  esac
done
echo "locked: $(grep -c '^[a-z].*==' requirements-dev.txt) packages in requirements-dev.txt"
