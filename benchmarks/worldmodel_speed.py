"""World-model speed: training steps per second (steps 1, 2.1 and 2.2), rollout time against objects and batch
(step 2.1 and step 2.2 models; the latter predicts the interaction edges of all m^2 pairs at every step) and the
time of ``infer`` on a few trajectories of a new scene.

    daft-bench speed worldmodel [--device cuda] [--threads 1] [--horizon 10]

The weights are untrained (speed does not depend on them).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import lightning as L
import torch

from worldmodel.api import DAFTWorldModel
from worldmodel.checkpoint import CORE_KEY
from worldmodel.synthetic import SyntheticWorld, write_hdf5
from worldmodel.training.datamodule import SymbolicTrajectoryData
from worldmodel.training.interactions import InteractionLearning
from worldmodel.training.modules import ActionBindingLearning, ClassLearning

OBJECTS = (2, 4, 8, 16)
BATCHES = (1, 256, 4096)
INTERACTION_BATCHES = (1, 256)  # step-2.2 rollouts: the m^2 pair GRUs make B=4096 at m=16 take minutes on a CPU
INFER_TRAJECTORIES, INFER_STEPS = 4, 30


class StepTimer(L.Callback):
    """Wall time of the training batches after a warm-up."""

    def __init__(self, warmup: int = 5) -> None:
        self.warmup, self.start, self.steps = warmup, 0.0, 0

    def on_train_batch_start(self, trainer, module, batch, batch_idx) -> None:
        if trainer.global_step == self.warmup:
            self.start = time.perf_counter()

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx) -> None:
        if trainer.global_step > self.warmup:
            self.steps = trainer.global_step - self.warmup

    def rate(self) -> float:
        return self.steps / (time.perf_counter() - self.start)


def training_rate(module: L.LightningModule, data: SymbolicTrajectoryData, steps: int, device: str) -> float:
    timer = StepTimer()
    trainer = L.Trainer(
        max_steps=steps, accelerator="gpu" if device.startswith("cuda") else "cpu", devices=1, logger=False,
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0,
        callbacks=[timer],
    )
    trainer.fit(module, data)
    return timer.rate()


def median_seconds(call, device: torch.device, repeats: int) -> float:
    """Median wall time of ``call()`` over ``repeats`` calls (synchronised on a GPU)."""
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        call()
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def rollout_seconds(model: DAFTWorldModel, objects: int, batch: int, horizon: int, repeats: int = 3) -> float:
    device = model.device
    states = torch.randn(objects, model.spec.state_size, device=device)
    classes = torch.randint(0, model.spec.num_classes, (objects,), device=device)
    actions = torch.rand(batch, horizon, model.spec.action_size, device=device)
    model.rollout(states, classes, actions[: min(batch, 8)])  # warm-up
    return median_seconds(lambda: model.rollout(states, classes, actions), device, repeats)


def infer_seconds(model: DAFTWorldModel, objects: int, repeats: int) -> float:
    device = model.device
    trajectories = torch.randn(INFER_TRAJECTORIES, INFER_STEPS + 1, objects, model.spec.state_size, device=device)
    classes = torch.randint(0, model.spec.num_classes, (objects,), device=device)
    return median_seconds(lambda: model.infer(trajectories, classes), device, repeats)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--train-steps", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3, help="timed rollout calls per cell (median)")


def run(args: argparse.Namespace) -> list[dict]:
    world = SyntheticWorld.sample(0)
    with tempfile.TemporaryDirectory() as tmp:
        single, multi = Path(tmp) / "single.h5", Path(tmp) / "multi.h5"
        write_hdf5(single, world, world.generate(100, 30, 1, seed=0), 0)
        write_hdf5(multi, world, world.generate(100, 30, (2, 4), seed=1), 1)
        data1 = SymbolicTrajectoryData(str(single), window=8, batch_size=64)
        step1 = ClassLearning(data1.data_spec)
        rates = {"1 (class learning, 1 object)": training_rate(step1, data1, args.train_steps, args.device)}
        ckpt = Path(tmp) / "step1.ckpt"
        torch.save({CORE_KEY: step1.core_config, "state_dict": step1.state_dict()}, ckpt)
        data2 = SymbolicTrajectoryData(str(multi), window=8, batch_size=64)
        step2 = ActionBindingLearning(data2.data_spec, str(ckpt))
        rates["2.1 (action binding, 2-4 objects)"] = training_rate(step2, data2, args.train_steps, args.device)
        ckpt2 = Path(tmp) / "step2.ckpt"
        torch.save({CORE_KEY: step2.core_config, "state_dict": step2.state_dict()}, ckpt2)
        relaxed = InteractionLearning(data2.data_spec, str(ckpt2), edge_estimator="relaxed")
        step22 = InteractionLearning(data2.data_spec, str(ckpt2))
        rates["2.2 (interactions and theta, 2-4 objects)"] = training_rate(step22, data2, args.train_steps, args.device)
        rates["2.2 with relaxed edges"] = training_rate(relaxed, data2, args.train_steps, args.device)
        model = DAFTWorldModel(step2.core.to(args.device))
        model22 = DAFTWorldModel(step22.core.to(args.device))
    print(f"device {args.device}, {args.threads} CPU thread(s); batch 64 windows of 8 steps")
    rows = [{"what": f"training step {step}", "steps_per_s": rate} for step, rate in rates.items()]
    for name, world_model, batches in (("step 2.1", model, BATCHES), ("step 2.2", model22, INTERACTION_BATCHES)):
        for m in OBJECTS:
            for b in batches:
                seconds = rollout_seconds(world_model, m, b, args.horizon, args.repeats)
                rows.append({"what": f"{name} rollout, horizon {args.horizon}", "objects": m, "batch": b,
                             "seconds": seconds})
                print(f"{name} rollout m={m} B={b}: {seconds:.4f} s", flush=True)
    for m in OBJECTS:
        rows.append({"what": f"infer, {INFER_TRAJECTORIES} trajectories of {INFER_STEPS} steps", "objects": m,
                     "seconds": infer_seconds(model22, m, args.repeats)})
    return rows
