"""Resource measurement: psutil figures of the process and CPU timers of components.

What each figure is, since they are easy to confuse:

- ``decision_cpu_s``: CPU seconds of this thread spent inside the o-agent's decisions (reset and
  every ``act``), from ``time.thread_time``; simulating the world is not in it.
- ``episode_cpu_s``: process CPU seconds (user + system) of the whole episode, world included.
- ``cpu_percent`` (per episode, episodes.csv): process CPU time over wall time of the episode,
  times 100 (100 = one core busy), the definition of psutil's ``Process.cpu_percent``, from the
  process and wall clocks at nanosecond resolution (:class:`EpisodeMonitor`). psutil's own reading
  moves in 10 ms clock ticks, noise on episodes of a few milliseconds, and costs two ``/proc``
  reads (about 28 µs) an episode, more than the env's steps of a short episode.
- ``cpu_percent_psutil`` (per job, metadata.json): psutil's ``Process.cpu_percent`` over the
  whole job, as the paper reports it (:class:`ProcessMonitor`).
- ``rss_mb``: psutil's resident set size of the process at the end of the episode.
- ``memory_percent``: psutil's ``Process.memory_percent``: that RSS as a percentage of the
  machine's RAM, the paper's "normalised" memory (recorded per job, in metadata.json).
- ``rss_peak_mb``: the process's peak resident set size so far (``getrusage`` ``ru_maxrss``), a
  high-water mark of the whole process, not of one episode.
- ``decision_mem_kb``: bytes held by the o-agent's decision state as its components count them
  (plan, buffers, weights), a model of its own memory rather than a process reading.
"""

from __future__ import annotations

import resource
import sys
import time
from dataclasses import dataclass

import psutil


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, in MiB."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # Linux reports KiB, macOS bytes.
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10


@dataclass
class Sample:
    """Process figures over one measured span."""

    cpu_s: float
    wall_s: float
    cpu_percent: float
    rss_mb: float
    rss_peak_mb: float
    memory_percent: float = float("nan")


class ProcessMonitor:
    """Measures spans of the current process with psutil (see the module docstring)."""

    def __init__(self) -> None:
        self._proc = psutil.Process()
        self._cpu0 = 0.0
        self._wall0 = 0.0

    def start(self) -> None:
        """Begin a span."""
        self._proc.cpu_percent(None)
        self._cpu0 = time.process_time()
        self._wall0 = time.perf_counter()

    def stop(self) -> Sample:
        """End the span started last and return its figures."""
        wall = time.perf_counter() - self._wall0
        cpu = time.process_time() - self._cpu0
        return Sample(
            cpu_s=cpu,
            wall_s=wall,
            cpu_percent=self._proc.cpu_percent(None),
            rss_mb=self._proc.memory_info().rss / 2**20,
            rss_peak_mb=peak_rss_mb(),
            memory_percent=self._proc.memory_percent(),
        )


class EpisodeMonitor:
    """Measures episodes cheaply: clocks for CPU and wall time, psutil for the resident set.

    What the runner pays per episode is a few clock reads and one psutil ``memory_info`` (about
    7 µs); ``cpu_percent`` is computed from the clocks (see the module docstring) and
    ``memory_percent`` from that RSS and the machine's RAM read once at construction.
    """

    def __init__(self) -> None:
        self._proc = psutil.Process()
        self._ram = float(psutil.virtual_memory().total)
        self._cpu0 = 0.0
        self._wall0 = 0.0

    def start(self) -> None:
        """Begin a span."""
        self._cpu0 = time.process_time()
        self._wall0 = time.perf_counter()

    def stop(self) -> Sample:
        """End the span started last and return its figures."""
        wall = time.perf_counter() - self._wall0
        cpu = time.process_time() - self._cpu0
        rss = self._proc.memory_info().rss
        return Sample(
            cpu_s=cpu,
            wall_s=wall,
            cpu_percent=100.0 * cpu / wall if wall > 0 else float("nan"),
            rss_mb=rss / 2**20,
            rss_peak_mb=peak_rss_mb(),
            memory_percent=100.0 * rss / self._ram,
        )


#: Either monitor: what :func:`sabench.runner.episode.run_episode` takes.
Monitor = ProcessMonitor | EpisodeMonitor
