"""The training chain step 1 -> 2.1 (-> 2.2) with resume, driven by the shipped configs in ``worldmodel/configs``.

A ``StepRecipe`` is what a step's config says: the LightningModule class, its options, the optimiser steps and
the data windows. ``trained`` fits a step once and reuses (or continues) its checkpoint on a later call;
``chain`` runs steps 1 and 2.1 and scores the result on a held-out file (``held_out``). The benchmarks and
``daft-worldmodel chain`` run the same code, so a figure of the README comes from the configs it names.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

import lightning as L
import torch
import yaml

from data.divergence import DivergenceGuard
from data.errors import UserError
from data.lightning_cli import interruptible
from data.ranges import count
from worldmodel.metrics import open_loop_error
from worldmodel.nn.model import object_transitions
from worldmodel.training.datamodule import SymbolicTrajectoryData
from worldmodel.training.interactions import EFFECT_MASKS
from worldmodel.training.modules import ActionBindingLearning, ClassLearning, WorldModelModule
from worldmodel.training.progress import ProgressLines

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
DATA_KEYS = ("window", "batch_size", "theta_context")  # the data options of a config that shape training


@dataclasses.dataclass(frozen=True)
class StepRecipe:
    """One training step as its config gives it."""

    module: type[WorldModelModule]
    options: dict[str, Any]  # the model's init_args, without init_from (the chain links the steps)
    steps: int  # optimiser steps (trainer.max_steps)
    data: dict[str, Any]  # SymbolicTrajectoryData options of DATA_KEYS

    @classmethod
    def read(cls, path: str | Path) -> StepRecipe:
        """The recipe of a ``daft-worldmodel fit`` config; a bare name is looked up in ``worldmodel/configs``."""
        path = Path(path)
        if not path.exists() and (CONFIGS / path).exists():
            path = CONFIGS / path
        config = yaml.safe_load(path.read_text())
        module_path, _, name = config["model"]["class_path"].rpartition(".")
        options = dict(config["model"].get("init_args") or {})
        options.pop("init_from", None)
        steps = config.get("trainer", {}).get("max_steps")
        if not steps or steps < 0:
            raise ValueError(f"{path}: the chain needs trainer.max_steps")
        data = {k: v for k, v in config.get("data", {}).items() if k in DATA_KEYS}
        return cls(getattr(importlib.import_module(module_path), name), options, steps, data)

    def option(self, name: str) -> Any:
        """An option of the module: the config's, else the constructor's default."""
        if name in self.options:
            return self.options[name]
        return inspect.signature(self.module.__init__).parameters[name].default

    def replace(self, steps: int | None = None, **options: Any) -> StepRecipe:
        """This recipe with other steps and options."""
        return dataclasses.replace(self, steps=self.steps if steps is None else steps, options={**self.options, **options})

    def make(self, data_spec: dict, init_from: Path | None = None, **switches: Any) -> WorldModelModule:
        """The step's module for data of ``data_spec``, started from ``init_from`` for the later steps."""
        start = {} if init_from is None else {"init_from": str(init_from)}
        return self.module(data_spec, **start, **self.options, **switches)

    def datamodule(self, path: str, **data_options: Any) -> SymbolicTrajectoryData:
        """The step's training data (all of ``path``: the chain does not validate)."""
        options = {"window": 1, "batch_size": 256, **self.data, **data_options}
        return SymbolicTrajectoryData(path, val_fraction=0.0, **options)


def fit(module: L.LightningModule, data: SymbolicTrajectoryData, steps: int, ckpt_dir: Path, seed: int,
        ckpt_path: Path | None = None) -> Path:
    """Train for ``steps`` optimiser steps (no validation), continuing from ``ckpt_path`` when given; keep the
    last checkpoint and return its path. A diverging run stops with a ``DivergenceError``, its last checkpoint
    kept as it was; Ctrl-C raises ``KeyboardInterrupt``."""
    L.seed_everything(seed, verbose=False)
    # Lightning writes save_last only beside a top-k save, so the one kept "top-k" file (no monitor: the latest,
    # at every epoch end) is last.ckpt itself, what resuming looks for; no version counter: a fresh fit replaces it
    checkpoint = L.pytorch.callbacks.ModelCheckpoint(dirpath=ckpt_dir, filename="last", save_top_k=1, enable_version_counter=False)
    trainer = L.Trainer(
        max_steps=steps, logger=False, callbacks=[checkpoint, ProgressLines(every_n_steps=500), DivergenceGuard()],
        enable_progress_bar=False, enable_model_summary=False, gradient_clip_val=1.0, limit_val_batches=0,
    )
    print(f"{ckpt_dir}: {type(module).__name__}, {steps} steps", flush=True)
    with interruptible(trainer):
        trainer.fit(module, data, ckpt_path=ckpt_path, weights_only=True if ckpt_path else None)
    return Path(checkpoint.best_model_path)


def trained(make_module: Callable[[], L.LightningModule], data, steps: int, ckpt_dir: Path, seed: int, resume: bool) -> Path:
    """A checkpoint trained for ``steps``: when resuming, ``ckpt_dir``'s last one if it got that far, else a fit
    continued from it (a run killed mid-fit left an earlier epoch's model there); otherwise a new fit."""
    last = ckpt_dir / "last.ckpt"
    if not (resume and last.exists()):
        return fit(make_module(), data, steps, ckpt_dir, seed)
    try:  # a kill while Lightning rewrote it (each epoch, in place) can leave it truncated
        saved = torch.load(last, map_location="cpu", weights_only=True)
        done, saved_hparams = saved["global_step"], saved["hyper_parameters"]
    except (RuntimeError, EOFError, KeyError) as error:
        raise UserError(f"{last}: unreadable checkpoint ({type(error).__name__}); delete it to fit that step again") from None
    # init_from names the previous step's file, which moves when a run's folder is copied; the rest must match,
    # a setting the checkpoint predates counting as its default
    module = make_module()
    defaults = {name: p.default for name, p in inspect.signature(type(module).__init__).parameters.items()}
    asked = {key: value for key, value in module.hparams.items() if key != "init_from"}
    changed = sorted(key for key, value in asked.items() if saved_hparams.get(key, defaults.get(key)) != value)
    if changed:
        raise UserError(f"{last}: trained with other settings ({', '.join(changed)}); use another --out or delete it")
    if done > steps:
        print(f"{last}: reusing a fit of {done} steps, more than the {steps} asked for", flush=True)
    if done >= steps:
        return last
    return fit(module, data, steps, ckpt_dir, seed, ckpt_path=last)


def held_out_data(test_path: str, data_options: dict, window: int) -> SymbolicTrajectoryData:
    """The windows of ``window`` steps of a held-out file that ``held_out`` scores."""
    return SymbolicTrajectoryData(test_path, window=window, batch_size=256, val_fraction=0.0, test_path=test_path,
                                  **data_options)


def held_out(ckpt: Path, test_path: str, data: SymbolicTrajectoryData, window: int) -> dict[str, float]:
    """Binding accuracy and 1-step / ``window``-step errors of a checkpoint on the held-out file ``test_path`` (its
    ``held_out_data``), and those of predicting no change (``copy_1``, ``copy_open_loop``: the scale of the errors,
    in the same units)."""
    module = ActionBindingLearning.load_from_checkpoint(ckpt, weights_only=True)
    try:
        module.core.spec.compatible_with(data.spec)
    except UserError as error:
        raise UserError(f"the held-out file {test_path} does not fit {ckpt}: {error}; hold out a file of the "
                        f"training files' kind") from None
    trainer = L.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False)
    metrics = trainer.test(module, data, verbose=False)[0]
    no_change, windows = torch.zeros(window), 0  # (window,) the error of predicting the first state, per step ahead
    no_change_1 = 0.0  # the one-step error of predicting the current state, over every step (as mse_1)
    with torch.no_grad():
        for batch in data.test_dataloader():
            states, _ = module.prepare(batch)  # (B, T + 1, K, n, d)
            mask = object_transitions(batch.valid)  # (B, T, K), the mask of the model's errors
            first = states[:, :1].expand(-1, window, -1, -1, -1)
            no_change += open_loop_error(first.flatten(-2), states[:, 1:].flatten(-2), mask) * len(states)
            no_change_1 += float(open_loop_error(states[:, :-1].flatten(-2), states[:, 1:].flatten(-2), mask).mean()) * len(states)
            windows += len(states)
    no_change /= windows  # weighted by batch size, as Lightning averages the logged test metrics
    return {"binding_acc": metrics.get("test/binding_acc", float("nan")), "mse_1": metrics["test/state_mse"],
            "mse_open_loop": metrics["test/open_loop_mse"], "copy_1": no_change_1 / windows, "copy_open_loop": float(no_change[-1])}


def steps_1_21(
    single: str, multi: str, out: Path, seed: int, step1: StepRecipe, step21: StepRecipe,
    data_options: dict | None = None, resume: bool = False,
) -> tuple[Path, Path]:
    """Step 1 on ``single`` in ``out/step1``, step 2.1 on ``multi`` in ``out/step2`` (``SymbolicTrajectoryData``
    options ``data_options``, e.g. the attributes to model); returns both checkpoints."""
    data_options = data_options or {}
    data1 = step1.datamodule(single, **data_options)

    def make1() -> ClassLearning:
        L.seed_everything(seed, verbose=False)  # the initial weights depend on the seed alone
        return step1.make(data1.data_spec)

    ckpt1 = trained(make1, data1, step1.steps, out / "step1", seed, resume)
    data2 = step21.datamodule(multi, **data_options)
    ckpt2 = trained(lambda: step21.make(data2.data_spec, ckpt1), data2, step21.steps, out / "step2", seed, resume)
    return ckpt1, ckpt2


def chain(
    single: str, multi: str, test: str, out: Path, seed: int, step1: StepRecipe, step21: StepRecipe,
    data_options: dict | None = None, window: int = 10, resume: bool = False,
) -> tuple[Path, dict[str, float]]:
    """``steps_1_21``, then the step-2.1 checkpoint and its ``held_out`` scores on ``test``."""
    data = held_out_data(test, data_options or {}, window)  # first: a missing or wrong file is refused before training
    _, ckpt2 = steps_1_21(single, multi, out, seed, step1, step21, data_options, resume)
    return ckpt2, held_out(ckpt2, test, data, window)


OVERRIDES = {"sparsity": "sparsity_weight", "warmup": "sparsity_warmup", "residual": "residual", "self_edges": "self_edges"}


def add_chain_arguments(parser: argparse.ArgumentParser) -> None:
    """Options that override the step-1 and step-2.1 configs (``chain_recipes``); left out, the config's value."""
    parser.add_argument("--steps1", type=count(1), default=None, help="optimiser steps of step 1 (default: the config's)")
    parser.add_argument("--steps2", type=count(1), default=None, help="optimiser steps of step 2.1 (default: the config's)")
    parser.add_argument("--sparsity", type=float, default=None, help="step-1 mask sparsity weight")
    parser.add_argument("--warmup", type=count(0), default=None, help="sparsity warm-up steps of step 1")
    parser.add_argument("--residual", action=argparse.BooleanOptionalAction, default=None,
                        help="predictors output each attribute's change (kept by the later steps)")
    parser.add_argument("--self-edges", action=argparse.BooleanOptionalAction, default=None,
                        help="every attribute's self edge kept on (kept by the later steps)")


def chain_recipes(args: argparse.Namespace, step1: StepRecipe, step21: StepRecipe) -> tuple[StepRecipe, StepRecipe]:
    """The recipes with the overrides of ``add_chain_arguments`` that were given."""
    options = {name: getattr(args, arg) for arg, name in OVERRIDES.items() if getattr(args, arg) is not None}
    return step1.replace(args.steps1, **options), step21.replace(args.steps2)


def read_chain(step1: str, step21: str) -> tuple[StepRecipe, StepRecipe]:
    """The recipes of a step-1 and a step-2.1 config (names in ``worldmodel/configs`` or paths)."""
    return StepRecipe.read(step1), StepRecipe.read(step21)


def add_step22_arguments(parser: argparse.ArgumentParser) -> None:
    """Step 2.2's data, effect masks and length in the step-2.2 benchmarks."""
    parser.add_argument("--episodes3", type=int, default=600, help="training episodes of step 2.2 (in scenes of --scene-episodes)")
    parser.add_argument("--scene-episodes", type=int, default=2,
                        help="episodes per scene of step 2.2's file; above 1, theta from another episode of the scene (theta_context)")
    parser.add_argument("--effect-masks", choices=EFFECT_MASKS, default="expected", help="masks the edge effects are scored under (InteractionLearning)")
    parser.add_argument("--steps3", type=int, default=3000, help="optimiser steps of step 2.2")
