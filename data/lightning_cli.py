"""The LightningCLI base of ``daft-perception`` and ``daft-worldmodel``: bad input is one line, what ran is what is
recorded, and no run ends normally after its loss ran away.

- A parse error (an unknown option, a value of the wrong type) is a :class:`UserError` instead of jsonargparse's
  usage text, so :func:`data.errors.run_command` prints it as one line.
- ``--ckpt_path`` is read first (a missing or corrupt file is one line), and a model setting that differs from the
  checkpoint's is refused: Lightning would otherwise replace the explicit value by the checkpoint's, or record the
  new value while the restored optimizer keeps running at the old one.
- Every ``fit`` carries the :class:`~data.divergence.DivergenceGuard` (``--divergence.factor``, ...).
- Ctrl-C during a run reaches :func:`data.errors.run_command` as a ``KeyboardInterrupt`` (:func:`interruptible`).
- Lightning's information lines (seed, devices, restored states) go to stdout with the run's progress
  (:func:`info_to_stdout`): stderr holds only what went wrong, one line for a refusal.
"""

from __future__ import annotations

import json
import logging
import re
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from jsonargparse import ArgumentError
from lightning.fabric.utilities.exceptions import MisconfigurationException
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from data.divergence import DivergenceGuard
from data.errors import UserError, one_line

#: ``--ckpt_path`` values that Lightning resolves itself, to a file in the checkpoint folder
LIGHTNING_CKPT_NAMES = ("last", "best", "hpc", "registry")
#: Checkpoint hyper-parameters that describe how Lightning saved them, not the model.
_BOOKKEEPING = ("_class_path", "_instantiator")


def read_ckpt(path: str | Path, flag: str = "--ckpt_path") -> dict[str, Any]:
    """The checkpoint at ``path`` (weights only, on the CPU), or a one-line :class:`UserError`."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{flag} {path}: no such checkpoint file")
    try:
        checkpoint = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as error:  # torch raises many types for a truncated or foreign file
        # past its first sentence torch advises turning weights_only off
        raise UserError(f"{flag} {path}: not a readable checkpoint (truncated or corrupt?): "
                        f"{one_line(error).split('. ')[0][:200]}") from None
    if not isinstance(checkpoint, dict):
        raise UserError(f"{flag} {path}: not a Lightning checkpoint")
    return checkpoint


def newest_last(folders: list[Path]) -> Path | None:
    """The checkpoint ``--ckpt_path last`` means, as Lightning picks it: the newest ``last.ckpt`` or ``last-vN.ckpt``
    in ``folders``; None when there is none."""
    found = [path for folder in folders for path in Path(folder).glob("last*.ckpt")
             if re.fullmatch(r"last(-v\d+)?", path.stem) and path.is_file()]
    return max(found, key=lambda path: path.stat().st_mtime) if found else None


def changed_settings(saved: dict[str, Any], given: dict[str, Any]) -> list[str]:
    """``name: checkpoint A, given B`` for every setting in both that differs (lists and tuples alike)."""
    def same(a: Any, b: Any) -> bool:
        return json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)

    return [f"{name}: checkpoint {saved[name]!r}, given {given[name]!r}" for name in sorted(set(saved) & set(given))
            if name not in _BOOKKEEPING and not same(saved[name], given[name])]


@contextmanager
def interruptible(trainer: pl.Trainer) -> Iterator[None]:
    """Run a ``trainer`` call in the block so that Ctrl-C raises ``KeyboardInterrupt``: Lightning ends a run it
    stopped for Ctrl-C with ``sys.exit(1)`` after its shutdown, and ignores Ctrl-C from then on."""
    handler = signal.getsignal(signal.SIGINT)
    try:
        yield
    except SystemExit:
        if not trainer.interrupted:
            raise
        raise KeyboardInterrupt from None
    finally:
        signal.signal(signal.SIGINT, handler)


class _SplitStream(logging.StreamHandler):
    """Information on stdout, warnings and errors on stderr (both read at each record: tests replace them)."""

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stdout if record.levelno < logging.WARNING else sys.stderr
        super().emit(record)


def info_to_stdout() -> None:
    """Send Lightning's information lines (devices, model summary, "Seed set to") to stdout, so that stderr holds
    only problems: a refused or stopped run's one line is all it shows."""
    for name in ("lightning", "lightning.pytorch", "lightning.fabric"):
        logger = logging.getLogger(name)
        for handler in [h for h in logger.handlers if type(h) is logging.StreamHandler]:  # Lightning's own
            split = _SplitStream()
            split.setLevel(handler.level)
            split.setFormatter(handler.formatter)
            logger.removeHandler(handler)
            logger.addHandler(split)


def _essentials(error: ArgumentError) -> str:
    """jsonargparse's many-line message of a bad value, on one line and without the types it also tried."""
    noise = ("Subtypes:", "Errors:", "Given value type:", "Given value:", "- Expected a <class 'NoneType'>")
    return one_line("\n".join(line for line in str(error).splitlines() if not line.strip().startswith(noise)))


class CheckedCLI(LightningCLI):
    """``LightningCLI`` with one-line parse errors, checked ``--ckpt_path`` and the divergence guard."""

    #: Model settings the CLI fills in itself at instantiation (``link_arguments`` targets): not compared with
    #: the checkpoint's (a subclass checks them on its own)
    linked_settings: tuple[str, ...] = ()

    def __init__(self, *args: Any, parser_kwargs: dict[str, Any] | None = None, **kwargs: Any) -> None:
        info_to_stdout()
        parser_kwargs = dict(parser_kwargs or {})
        parser_kwargs["exit_on_error"] = False
        for command in self.subcommands():
            parser_kwargs[command] = {**parser_kwargs.get(command, {}), "exit_on_error": False}
        try:
            super().__init__(*args, parser_kwargs=parser_kwargs, **kwargs)
        except ArgumentError as error:
            raise UserError(_essentials(error)) from None

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_lightning_class_args(DivergenceGuard, "divergence")

    def checkpoint_file(self, ckpt_path: str) -> Path | None:
        """The file ``--ckpt_path`` names, None for Lightning's names (a subclass resolves those it can find)."""
        return None if ckpt_path in LIGHTNING_CKPT_NAMES else Path(ckpt_path)

    def check_checkpoint(self, checkpoint: dict[str, Any], path: Path) -> None:
        """Raise :class:`UserError` unless ``checkpoint`` fits the configured model (a subclass adds its checks)."""

    def instantiate_trainer(self, **kwargs: Any) -> pl.Trainer:
        try:
            return super().instantiate_trainer(**kwargs)
        except MisconfigurationException as error:  # Lightning's refusal of a trainer setting
            raise UserError(one_line(error)) from None

    def _run_subcommand(self, subcommand: str) -> None:
        with interruptible(self.trainer):
            super()._run_subcommand(subcommand)

    def _parse_ckpt_path(self) -> None:
        subcommand = self.config.get("subcommand")
        ckpt_path = self.config[subcommand].get("ckpt_path") if subcommand else None
        path = self.checkpoint_file(str(ckpt_path)) if ckpt_path is not None else None
        if path is not None:
            self.config[subcommand].ckpt_path = str(path)  # what is checked is what Lightning loads
            checkpoint = read_ckpt(path)
            self.check_checkpoint(checkpoint, path)
            model = self.config[subcommand].get("model")
            init_args = model.get("init_args", model) if model is not None else None  # subclass mode or not
            given = init_args.as_dict() if init_args is not None else {}
            given = {name: value for name, value in given.items() if name not in self.linked_settings}
            changed = changed_settings(checkpoint.get("hyper_parameters") or {}, given)
            if changed:
                raise UserError(f"--ckpt_path {path} was trained with other model settings ({'; '.join(changed[:3])}"
                                f"{'; ...' if len(changed) > 3 else ''}); a resumed or scored model runs as it was "
                                f"trained: drop the changed settings, or train a new model without --ckpt_path")
        super()._parse_ckpt_path()
