"""Work beside the report's own process: sources compiled side by side, their figures drawn by
whichever process is free, and the figures of a lone source drawn while its tables are made.

A function that draws a figure and writes it to a file, returning nothing, carries
:func:`background`. Called:

- inside :func:`workers` (a report of one source), it is handed to a worker process (forked: it
  has every module the report has, and copies of the arguments) and returns at once; :func:`wait`
  waits for every figure handed out, re-raises the first error of one, and counts the workers'
  drawing as figure time (:mod:`sabench.report.clock`);
- in a source compiled by :func:`each` (several sources), it is kept and handed back with the
  source's result, and :func:`each` draws it in the next free worker (a large source's figures
  then share the workers with the other sources);
- elsewhere, it draws right away.

A report writes the same files whichever way it ran.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from contextlib import contextmanager
from typing import Any, TypeVar

from sabench.report import clock

F = TypeVar("F", bound=Callable[..., None])
T = TypeVar("T")

#: Worker processes of a report (None: draw in the report's own process).
WORKERS = min(2, os.cpu_count() or 1)

_pool: ProcessPoolExecutor | None = None
_pending: list[Future[float]] = []
_in_worker = False
#: Where a call of :func:`each` in a worker sends the figures it makes (the parent draws them
#: in the next free worker), the index of that call (None: draw them), and how many it sent.
_outbox: Any = None
_call: int | None = None
_sent = [0]


def _mark_worker() -> None:
    global _in_worker
    _in_worker = True


def in_worker() -> bool:
    """Whether this is a worker process of :func:`workers` or :func:`each`."""
    return _in_worker


def _draw(func: Callable[..., None], args: tuple[object, ...], kwargs: dict[str, object]) -> float:
    """Run ``func`` in a worker; the seconds it took."""
    started = time.perf_counter()
    func(*args, **kwargs)
    return time.perf_counter() - started


def background(func: F) -> F:
    """Draw the decorated figure in a worker inside :func:`workers`, else right away (its time is
    figure time either way)."""

    @functools.wraps(func)
    def draw(*args: object, **kwargs: object) -> None:
        if _call is not None:
            _outbox.put((_call, (draw, args, kwargs)))
            _sent[0] += 1
            return
        if _pool is None or _in_worker:
            with clock.phase("figures"):
                func(*args, **kwargs)
            return
        _pending.append(_pool.submit(_draw, draw, args, kwargs))

    return draw  # type: ignore[return-value]


@contextmanager
def workers(count: int | None = WORKERS) -> Iterator[None]:
    """Hand the figures drawn inside to ``count`` worker processes (None or 0: none; nor where
    processes cannot be forked). Waits for them all on the way out."""
    global _pool
    if not count or _pool is not None or "fork" not in multiprocessing.get_all_start_methods():
        yield
        return
    _pool = ProcessPoolExecutor(
        max_workers=count,
        mp_context=multiprocessing.get_context("fork"),
        initializer=_mark_worker,
    )
    try:
        yield
        wait()
    finally:
        pool, _pool = _pool, None
        _pending.clear()
        pool.shutdown(wait=True, cancel_futures=True)


def wait() -> None:
    """Wait for every figure handed out; count their drawing as figure time; re-raise the first
    error of one."""
    pending = list(_pending)
    _pending.clear()
    error: BaseException | None = None
    for future in pending:
        try:
            clock.add({"figures": future.result()})
        except BaseException as err:  # the first is raised, after every figure is done
            error = error or err
    if error is not None:
        raise error


def _compile(
    func: Callable[..., T], args: tuple[object, ...], index: int
) -> tuple[T, dict[str, float], int]:
    """Run call ``index`` of :func:`each` in a worker from zeroed clocks, sending the figures it
    makes to the parent as it makes them: its result, its time by phase and how many it sent."""
    global _call
    clock.reset()
    _call, _sent[0] = index, 0
    try:
        return func(*args), clock.spent(), _sent[0]
    finally:
        _call = None


def each(
    func: Callable[..., T], calls: Sequence[tuple[object, ...]], count: int | None = WORKERS
) -> Iterator[tuple[int, T, dict[str, float]]]:
    """``func(*args)`` for each ``args`` of ``calls``, ``count`` at a time in worker processes
    (no ``count``, or no fork: all in this process), started in the order given (largest
    first); the figures a call makes are sent here as it makes them and drawn by the next free
    worker, before the next call starts. Yields ``(index, result, time by phase)`` of each call
    once it and its figures are done. An error of a call or a figure is raised as it ends."""
    global _outbox
    if not count or "fork" not in multiprocessing.get_all_start_methods():
        for i, args in enumerate(calls):
            clock.reset()
            result = func(*args)
            yield i, result, clock.spent()
        return
    context = multiprocessing.get_context("fork")
    _outbox = context.SimpleQueue()  # the workers, forked later, inherit it
    waiting = list(enumerate(calls))
    figures: list[tuple[int, tuple[Callable[..., None], tuple[object, ...], dict]]] = []
    running: dict[Future, tuple[str, int]] = {}
    ended: dict[int, tuple[T, dict[str, float], int]] = {}
    drawn: dict[int, int] = {}
    drawing: dict[int, float] = {}

    def receive() -> None:
        while not _outbox.empty():
            figures.append(_outbox.get())

    try:
        with ProcessPoolExecutor(
            max_workers=count, mp_context=context, initializer=_mark_worker
        ) as pool:
            try:
                while waiting or figures or running:
                    receive()
                    while len(running) < count and (figures or waiting):
                        if figures:
                            i, (draw, args, kwargs) = figures.pop(0)
                            running[pool.submit(_draw, draw, args, kwargs)] = ("figure", i)
                        else:
                            i, args = waiting.pop(0)
                            running[pool.submit(_compile, func, args, i)] = ("call", i)
                    done, _ = futures_wait(running, timeout=0.05, return_when=FIRST_COMPLETED)
                    for future in done:
                        kind, i = running.pop(future)
                        if kind == "call":
                            ended[i] = future.result()
                            receive()  # its figures were sent before it ended
                        else:
                            drawing[i] = drawing.get(i, 0.0) + future.result()
                            drawn[i] = drawn.get(i, 0) + 1
                        if i in ended and drawn.get(i, 0) == ended[i][2]:
                            result, times, _ = ended.pop(i)
                            times["figures"] = times.get("figures", 0.0) + drawing.get(i, 0.0)
                            yield i, result, times
            finally:
                for future in running:
                    future.cancel()
    finally:
        _outbox = None
