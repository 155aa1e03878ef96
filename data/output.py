"""The one way a ``daft-*`` command writes a file: nothing the user gave is destroyed.

:func:`writing` refuses an output that is one of the command's inputs, refuses an existing file unless the
command was given ``--overwrite``, holds a lock on the output for the whole run (a second writer gets a one-line
refusal naming the first), and hands out a temporary name beside the output that is renamed onto it only when the
write completed, so a kill or an error leaves the old file as it was.

    with writing(args.out, inputs=[args.data, args.ckpt], overwrite=args.overwrite) as tmp:
        write_something(tmp)
"""

from __future__ import annotations

import fcntl
import os
import shlex
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from data.errors import UserError

if TYPE_CHECKING:
    import rerun


class OutputError(UserError):
    """An output that would destroy an input or an existing file, or that another run is writing."""


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether two paths name one file (also through links), existing or not."""
    a, b = Path(a), Path(b)
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist
        return False


def refuse_inputs(out: str | os.PathLike, inputs: Iterable[str | os.PathLike | None], flag: str = "--out") -> None:
    """Raise :class:`OutputError` when ``out`` is one of ``inputs`` (None entries are skipped)."""
    for given in inputs:
        if given is not None and same_file(out, given):
            raise OutputError(f"{flag} {out} is one of the command's inputs; choose another {flag}")


def temporary_name(path: Path) -> Path:
    """A hidden name beside ``path`` that keeps its suffix (matplotlib and others pick the format from it)."""
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


class OutputLock:
    """An exclusive lock on ``path`` for this process, held through ``.NAME.lock`` beside it.

    The lock file records its holder (process id and command line) for the refusal of a second writer, and is
    removed on release; an acquirer checks that the file it locked is still the one at that name, since a holder
    may have removed it in between.
    """

    def __init__(self, path: str | os.PathLike, flag: str = "--out") -> None:
        self.path, self.flag = Path(path), flag
        self.lock_path = self.path.with_name(f".{self.path.name}.lock")
        self._fd: int | None = None

    def acquire(self) -> None:
        self.lock_path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 4096).decode(errors="replace").strip() or "another process"
                os.close(fd)
                raise OutputError(f"{self.path} is being written by another run ({holder}); wait for it to end or "
                                  f"choose another {self.flag}") from None
            try:
                if os.fstat(fd).st_ino == os.stat(self.lock_path).st_ino:
                    break
            except FileNotFoundError:
                pass
            os.close(fd)  # the holder removed the file we locked: lock the new one
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}: {shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])}".encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            self.lock_path.unlink(missing_ok=True)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> OutputLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


@contextmanager
def writing(out: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = (), overwrite: bool = False,
            flag: str = "--out") -> Iterator[Path]:
    """Yield a temporary path to write ``out`` to; it becomes ``out`` when the block ends without an error."""
    out = Path(out)
    refuse_inputs(out, inputs, flag)
    if out.is_dir():
        raise OutputError(f"{flag} {out} is a folder; give the file name to write")
    with OutputLock(out, flag):
        if out.exists() and not overwrite:
            raise OutputError(f"{out} exists; choose another {flag}, or pass --overwrite to replace it")
        tmp = temporary_name(out)
        try:
            yield tmp
            if not tmp.is_file():
                raise RuntimeError(f"the command finished without writing {out}")  # a bug, not the user's
            os.replace(tmp, out)
        finally:
            tmp.unlink(missing_ok=True)


@contextmanager
def _rerun_on() -> Iterator[None]:
    """``RERUN`` unset for the block: the SDK reads it whenever it makes a stream, a recording or the one a
    blueprint is sent through, and makes a stream that drops everything under ``RERUN=off``."""
    masked = os.environ.pop("RERUN", None)
    try:
        yield
    finally:
        if masked is not None:
            os.environ["RERUN"] = masked


def file_stream(application_id: str, path: str | os.PathLike, recording_id: str | None = None,
                default_blueprint=None) -> rerun.RecordingStream:
    """A Rerun stream saving to ``path`` (call :func:`close_stream` when done), also under ``RERUN=off``.

    ``RERUN=off`` is for not spawning or connecting to a viewer; a file the user asked for is written anyway (the
    SDK would otherwise drop every log call and leave no file).
    """
    import rerun as rr  # here: most commands that write a file write no recording

    with _rerun_on():
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        rec.save(path, default_blueprint=default_blueprint)  # before any log: a stream without a sink buffers in memory
    return rec


def send_blueprint(rec: rerun.RecordingStream, blueprint) -> None:
    """``rec.send_blueprint(blueprint)`` that reaches a :func:`file_stream` file also under ``RERUN=off``."""
    with _rerun_on():
        rec.send_blueprint(blueprint)


def close_stream(rec: rerun.RecordingStream) -> None:
    """Write everything logged to the file and close it."""
    rec.flush()
    rec.disconnect()
