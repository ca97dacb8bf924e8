#!/bin/sh
# Run the example controller beside the package's own on the same episodes, then report and
# compare them. From this folder, with the project's virtualenv active (`python` on the PATH):
#   . ../../.venv/bin/activate && sh run.sh
set -e
cd "$(dirname "$0")"
python -m sabench.run "hydra.searchpath=[file://$PWD/myconf]" controller=keepaway \
  -m radius=0,3 size=12 episodes=50 progress=false hydra.sweep.dir=outputs/keepaway
python -m sabench.run controller=game -m radius=0,3 size=12 episodes=50 progress=false \
  hydra.sweep.dir=outputs/game
python -m sabench.report outputs/keepaway --out outputs/keepaway-report
python -m sabench.compare outputs/game outputs/keepaway --out outputs/compare
