#!/usr/bin/env bash
# install/venv.sh NAME: make .venv hold exactly the lock NAME (install/inputs.py FILES)
# (NAME: dev or serve) and the project itself, editable.
#
# The venv is never patched: when the lock or the package's metadata changed since it was
# made, it is removed and made anew, so it cannot keep a package the lock no longer names.
# A dev venv serves `serve` too (requirements.txt is resolved under requirements-dev.txt, same versions).
# Every package comes from the lock with its sha256 hash (pip --require-hashes --no-deps);
# the package itself is built without build isolation, from the locked setuptools.
set -euo pipefail
cd "$(dirname "$0")/.."
NAME=${1:?usage: install/venv.sh dev|serve}
PY=${PY:-python3}
VENV=.venv
LOCK=$(python3 install/inputs.py --file "$NAME")
[ -f "$LOCK" ] || { echo "venv.sh: no lock $LOCK" >&2; exit 2; }

fingerprint() {  # fingerprint NAME: the lock's and the package metadata's hashes
  cat "$(python3 install/inputs.py --file "$1")" pyproject.toml setup.py | sha256sum | cut -d' ' -f1
}
want="$NAME $(fingerprint "$NAME")"
for stamp in "$VENV/.stamp-$NAME" "$VENV/.stamp-dev"; do
  if [ -f "$stamp" ]; then
    have=$(cat "$stamp")
    if [ "$have" = "$want" ] || [ "$have" = "dev $(fingerprint dev)" ]; then
      exit 0
    fi
  fi
done

T0=$SECONDS
echo "venv.sh: making $VENV from $LOCK"
rm -rf "$VENV"
"$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --no-deps --require-hashes -r "$LOCK"
# setuptools warns on every editable install that folders of the working directory may
# shadow the package: here they are the package.
PYTHONWARNINGS="ignore:Editable installation" \
  "$VENV/bin/python" -m pip install -q --no-deps --no-build-isolation -e .
"$VENV/bin/python" -m pip check
"$VENV/bin/python" -m celldepth.api.grpc.build
echo "$want" >"$VENV/.stamp-$NAME"
echo "venv.sh: $VENV holds $LOCK ($((SECONDS - T0)) s)"
