#!/usr/bin/env bash
# Makes the Python virtual environment with the reference NIR clients (nir, snnTorch, Norse)
# that the NIR tests check against, and prints its python: `export NIR_PYTHON=$(bash
# scripts/nir-clients.sh)`. Idempotent: an environment made from the same pins is reused.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${1:-.venv-nir}"
requirements=tests/nir/requirements.txt
# Norse 1.1.0 is pinned apart, without its dependencies: it asks for torchvision, which
# only its example tasks use.
norse=norse==1.1.0
stamp="$venv/.pins"
pins="$(cat "$requirements"; echo "$norse")"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$pins" ]; then
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$requirements" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check --no-deps "$norse" >&2
  "$venv/bin/python" -c "import nir, norse.torch, snntorch.export_nir" >&2
  echo "$pins" > "$stamp"
fi
echo "$(cd "$venv" && pwd)/bin/python"
