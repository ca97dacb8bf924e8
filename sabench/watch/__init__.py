"""``python -m sabench.watch``: replay one episode of a run config and write it as an animation.

Examples:
    python -m sabench.watch controller=game estimator=gru seed=0 --episode 3 --out ep.gif
    python -m sabench.watch size=30 radius=5 --episode 12 --out ep.gif --frames ep-frames/
    python -m sabench.watch controller.belief=region --frames frames/ --fps 2

Data sheet:

- **Input.** Any run key of ``python -m sabench.run`` (Hydra overrides of ``conf/config.yaml``,
  checked by the same preflight, so a bad key is refused with the same line), one config
  (no sweep), ``task=navigate``. Flags: ``--episode N`` (default 0, ``0 <= N < episodes``),
  ``--out PATH`` (``.gif``; ``.mp4`` where matplotlib's ffmpeg writer is available),
  ``--frames DIR`` (one PNG per frame, ``step-0000.png``...; stale ``step-*.png`` of a longer
  episode are removed), ``--fps`` (default 4, at most 50). At least one of ``--out``/``--frames``.
- **The episode.** Episode ``N`` of the config's ``seed``, run through
  :func:`sabench.runner.episode.run_episode` with the env, agent, sensing policy and calibrated
  regions a job builds, after the job's untimed warm-up episode; where the o-agent carries state
  from one episode to the next (``controller.belief=region`` with ``conformal.method=adaptive``:
  the adaptive levels) episodes ``0..N-1`` are replayed first too. It is the job's episode ``N``:
  its row of ``episodes.csv`` is the job's, timings aside (tested).
- **Frames.** Exactly one per step (no initial frame). Frame ``t`` shows the decision of step
  ``t`` at the cells before the move: the scanned window tinted, its line-of-sight cells, every
  x-agent at its true cell (filled: seen, hollow: hidden), for a hidden tracked one the
  estimator's distribution of its cell as a heatmap with its mode (and, under
  ``controller.belief=region``, the calibrated region outlined), arrows to where everyone went;
  a title with the step, the branch of the decision flow and the collisions so far; a legend
  naming every symbol. 600 x 690 pixels; a size-15 episode's GIF is 5-15 KB a frame.
- **Output.** Written atomically; one line on stderr says what and where. Bad input is one line
  (``sabench: error: ...``) and exit status 2 before anything runs or is written.
"""

from sabench.watch.cli import WatchArgs, main, parse_args, write_outputs
from sabench.watch.draw import FrameDrawer, gif_bytes
from sabench.watch.replay import Frame, Replay, build_agent, load_config, replay

__all__ = [
    "Frame",
    "FrameDrawer",
    "Replay",
    "WatchArgs",
    "build_agent",
    "gif_bytes",
    "load_config",
    "main",
    "parse_args",
    "replay",
    "write_outputs",
]
