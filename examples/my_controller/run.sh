#!/bin/sh
# Run the example controller beside the package's own on the same episodes, then report and
# compare them. From anywhere: `sh examples/my_controller/run.sh`.
#
# The Python it runs: $PYTHON if set, else the project's .venv (`make install` at the top of the
# checkout creates it), else `python` on the PATH. The results go under $OUT (default: the
# outputs/ folder beside this script).
set -e
here=$(cd "$(dirname "$0")" && pwd)
out=${OUT:-$here/outputs}
if [ -z "${PYTHON:-}" ]; then
  if [ -x "$here/../../.venv/bin/python" ]; then PYTHON=$here/../../.venv/bin/python; else PYTHON=python; fi
fi
if ! "$PYTHON" -c "import sabench" >/dev/null 2>&1; then
  echo "run.sh: '$PYTHON' cannot import sabench: run 'make install' at the top of the checkout" \
    "(it creates .venv), or set PYTHON=/path/to/a/python/with/sabench" >&2
  exit 2
fi
# `python -m` puts the working folder on the path: keepaway.py is found from here.
cd "$here"
"$PYTHON" -m sabench.run "hydra.searchpath=[file://$here/myconf]" controller=keepaway \
  -m radius=0,3 size=12 episodes=50 progress=false "hydra.sweep.dir=$out/keepaway"
"$PYTHON" -m sabench.run controller=game -m radius=0,3 size=12 episodes=50 progress=false \
  "hydra.sweep.dir=$out/game"
"$PYTHON" -m sabench.report "$out/keepaway" --out "$out/keepaway-report"
"$PYTHON" -m sabench.compare "$out/game" "$out/keepaway" --out "$out/compare"
