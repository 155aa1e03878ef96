"""How every ``daft-*`` command ends on bad input: one line on stderr, exit code 2, no traceback.

A :class:`UserError` (and its subclasses: bad data, bad checkpoints, mismatched settings) names the problem and
the fix. :func:`run_command` turns it into that line; Ctrl-C becomes one line saying how to go on, and a reader
that closed the pipe (``daft-data info F | head -n 1``) ends the command quietly. Any other exception is a bug and
keeps its traceback.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from multiprocessing.pool import Pool
from typing import Any, NoReturn

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a command stopped by Ctrl-C


class UserError(ValueError):
    """Bad input the user can fix; the message names the file or value and the fix."""


def one_line(message: object) -> str:
    """``message`` on one line: wrapped or listed parts (as jsonargparse writes them) joined by spaces."""
    lines = [line.strip() for line in str(message).splitlines()]
    return " ".join(line for line in lines if line)


def run_command(prog: str, body: Callable[[], object], interrupted: str = "nothing was finished") -> int:
    """Run ``body`` and return the exit code: 0, or 2 after a one-line ``prog: error: ...`` for a
    :class:`UserError`, or 130 after ``prog: interrupted; {interrupted}`` for Ctrl-C."""
    try:
        body()
        sys.stdout.flush()  # here, not at exit: a reader that has gone is then still ours to handle
    except UserError as error:
        print(f"{prog}: error: {one_line(error)}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted; {interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader has gone; Python would complain again when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    return 0


@contextmanager
def _workers_leave_interrupts() -> Iterator[None]:
    """Start worker processes in this block: they leave Ctrl-C to the parent, which ends the pool (a worker would
    print a traceback). An ignored signal stays ignored through the workers' start, from their first instruction."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def worker_pool(processes: int, initializer: Callable[..., object] | None = None,
                initargs: tuple[Any, ...] = ()) -> Pool:
    """A pool of spawned workers that leave Ctrl-C to the parent and end when the parent does.

    A worker that outlived a killed command would finish its job and write it into the command's output folder,
    where a rerun with other settings (after ``--overwrite`` cleared the folder) would take it for its own.
    """
    with _workers_leave_interrupts():
        return mp.get_context("spawn").Pool(processes, _start_worker, (os.getpid(), initializer, initargs))


def _start_worker(parent: int, initializer: Callable[..., object] | None, initargs: tuple[Any, ...]) -> None:
    threading.Thread(target=_end_with, args=(parent,), daemon=True).start()
    if initializer is not None:
        initializer(*initargs)


def _end_with(parent: int) -> None:
    while os.getppid() == parent:  # an orphan is handed to another process
        time.sleep(0.5)
    os._exit(EXIT_INTERRUPTED)


class Parser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line (``prog: error: ... (see prog --help)``), exit code 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR)
