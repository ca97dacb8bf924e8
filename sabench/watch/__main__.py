"""``python -m sabench.watch``."""

from sabench.watch.cli import main

main()
