"""Training throughput and peak memory of Slot Attention (a plain eager baseline against the project's model) and AIR.

    daft-bench speed perception                       # CPU, both configs
    daft-bench speed perception --device cuda --batch-size 64
    daft-bench speed perception --configs --air air_sprites_cpu air_stacking_cpu   # AIR only

Configs: ``reference`` (the 64x64 architecture of perception/configs/slot_attention_sprites.yaml) and ``cpu``
(perception/configs/slot_attention_sprites_cpu.yaml). A training step is forward, pixel-MSE backward and an Adam
step of the auto-encoder. ``eager`` is a straightforward re-implementation written below; ``optimised`` is
``perception.SlotAttentionAutoEncoder`` in channels-last memory format, compiled in place with ``torch.compile``
and under bf16 autocast where the hardware computes in bf16 (a GPU, or a CPU with AMX or AVX512-BF16;
``--bf16 off`` to time fp32 only). Both start from the same weights and slots; the script prints how far their
loss and gradients differ before timing. Training in bf16 is ``--trainer.precision bf16-mixed``. ``--air`` times
``perception.AIR`` of the named configs (a sampled pass, ELBO and REINFORCE backward, an Adam step). Each
measurement runs in a fresh process so peak memory is its own; throughput uses the median step time.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import resource
import time
from pathlib import Path

import torch
import yaml
from torch import nn
from torch.nn import functional as F

CONFIGS = {
    "reference": "perception/configs/slot_attention_sprites.yaml",
    "cpu": "perception/configs/slot_attention_sprites_cpu.yaml",
}
AIR_CONFIGS = {name: f"perception/configs/{name}.yaml" for name in ("air_sprites_cpu", "air_stacking_cpu", "air_sprites",
                                                                     "air_stacking")}
ROOT = Path(__file__).resolve().parents[1]


def init_args(config: str) -> dict:
    """The model arguments of a config file (relative to the checkout)."""
    with open(ROOT / config) as f:
        return yaml.safe_load(f)["model"]["init_args"]


def model_args(name: str) -> dict:
    args = init_args(CONFIGS[name])
    return {**args, "learned_init": False, "implicit_grad": False}  # same computation in both implementations


# --- baseline: a plain eager implementation with the same parameter names --------------------------------------


class Namespace(nn.Module):
    """A container so the baseline's parameter names match the project's model."""


def grid(h: int, w: int) -> torch.Tensor:
    ys, xs = torch.linspace(0, 1, h), torch.linspace(0, 1, w)
    g = torch.stack(torch.meshgrid(ys, xs, indexing="ij"), -1)
    return torch.cat([g, 1 - g], -1)[None]  # (1, H, W, 4)


class EagerSlotAutoEncoder(nn.Module):
    """Slot Attention auto-encoder written the direct way: NCHW float32, a Python loop over iterations."""

    def __init__(self, a: dict) -> None:
        super().__init__()
        h, w = a["resolution"]
        c, k, d, f, ek, dk = 3, a["num_slots"], a["slot_dim"], a["feature_dim"], a["encoder_kernel"], a["decoder_kernel"]
        self.k, self.iters, self.res = k, a["iters"], (h, w)
        enc, dec, sa = Namespace(), Namespace(), Namespace()
        chans = a["encoder_channels"]
        enc.convs = nn.Sequential(*[m for ci, co in zip([c, *chans[:-1]], chans) for m in (nn.Conv2d(ci, co, ek, 1, ek // 2), nn.ReLU())])
        enc.pos, enc.pos.proj = Namespace(), nn.Linear(4, chans[-1])
        enc.norm = nn.LayerNorm(chans[-1])
        enc.mlp = nn.Sequential(nn.Linear(chans[-1], f), nn.ReLU(), nn.Linear(f, f))
        sa.slots_mu, sa.slots_log_sigma = nn.Parameter(torch.zeros(1, 1, d)), nn.Parameter(torch.zeros(1, 1, d))
        sa.norm_inputs, sa.norm_slots, sa.norm_mlp = nn.LayerNorm(f), nn.LayerNorm(d), nn.LayerNorm(d)
        sa.to_q, sa.to_k, sa.to_v = nn.Linear(d, d, bias=False), nn.Linear(f, d, bias=False), nn.Linear(f, d, bias=False)
        sa.gru = nn.GRUCell(d, d)
        sa.mlp = nn.Sequential(nn.Linear(d, a["slot_mlp_dim"]), nn.ReLU(), nn.Linear(a["slot_mlp_dim"], d))
        dchans = a["decoder_channels"]
        dstrides = a.get("decoder_strides") or [1] * len(dchans)
        up = math.prod(dstrides)
        self.broadcast = (h // up, w // up)  # the decoder tiles the slots on this grid, then upsamples
        dec.pos, dec.pos.proj = Namespace(), nn.Linear(4, d)
        dec.convs = nn.Sequential(
            *[m for ci, co, s in zip([d, *dchans[:-1]], dchans, dstrides)
              for m in (nn.ConvTranspose2d(ci, co, dk, s, dk // 2, output_padding=s - 1), nn.ReLU())],
            nn.ConvTranspose2d(dchans[-1], c + 1, 3, 1, 1),
        )
        self.encoder, self.decoder, self.slot_attention = enc, dec, sa
        self.register_buffer("grid", grid(h, w), persistent=False)
        self.register_buffer("decoder_grid", grid(*self.broadcast), persistent=False)

    def forward(self, image: torch.Tensor, slots: torch.Tensor) -> torch.Tensor:
        enc, sa, dec = self.encoder, self.slot_attention, self.decoder
        x = enc.convs(image * 2 - 1).permute(0, 2, 3, 1) + enc.pos.proj(self.grid)
        x = enc.mlp(enc.norm(x.flatten(1, 2)))  # (B, N, F)
        x = sa.norm_inputs(x)
        k, v = sa.to_k(x), sa.to_v(x)
        b, n_slots, d = slots.shape
        for _ in range(self.iters):
            q = sa.to_q(sa.norm_slots(slots)) * d**-0.5
            attn = torch.softmax(q @ k.transpose(1, 2), dim=1) + 1e-8
            updates = (attn / attn.sum(-1, keepdim=True)) @ v
            slots = sa.gru(updates.reshape(-1, d), slots.reshape(-1, d)).reshape(b, n_slots, d)
            slots = slots + sa.mlp(sa.norm_mlp(slots))
        h, w = self.res
        z = slots.reshape(b * n_slots, 1, 1, d).expand(-1, *self.broadcast, -1) + dec.pos.proj(self.decoder_grid)
        out = dec.convs(z.permute(0, 3, 1, 2)).reshape(b, n_slots, -1, h, w)
        rgb, alpha = out[:, :, :-1], out[:, :, -1:].softmax(1)
        return (rgb * alpha).sum(1)


# --- the project's model, optimised ------------------------------------------------------------------------------


def project_model(a: dict, device: str, compile_model: bool) -> nn.Module:
    from perception import SlotAttentionAutoEncoder

    model = SlotAttentionAutoEncoder(**a).to(device).to(memory_format=torch.channels_last)
    if compile_model:
        for module in (model.encoder, model.slot_attention, model.decoder):
            module.compile()
    return model


def native_bf16(device: str) -> bool:
    """Whether ``device`` computes in bf16 natively: any GPU here, a CPU with AMX or AVX512-BF16 (oneDNN's own
    check also says yes on plain AVX-512, where bf16 is emulated and slower)."""
    return device == "cuda" or torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()


def loss_fn(variant: str, model: nn.Module, image: torch.Tensor, slots: torch.Tensor, device: str, bf16: bool) -> torch.Tensor:
    if variant == "eager":
        return F.mse_loss(model(image, slots), image)
    with torch.autocast(device, torch.bfloat16, enabled=bf16):
        recon = model(image.contiguous(memory_format=torch.channels_last), init_slots=slots).recon
    return F.mse_loss(recon.float(), image)


def measure(config: str, variant: str, bf16: bool, device: str, batch_size: int, steps: int, threads: int, queue) -> None:
    """One (config, variant) run in its own process; puts a result dict on ``queue``."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    a = model_args(config)
    model = EagerSlotAutoEncoder(a).to(device) if variant == "eager" else project_model(a, device, compile_model=True)
    image = torch.rand(batch_size, 3, *a["resolution"], device=device)
    slots = torch.randn(batch_size, a["num_slots"], a["slot_dim"], device=device)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-4)

    def step() -> torch.Tensor:
        optimiser.zero_grad(set_to_none=True)
        loss = loss_fn(variant, model, image, slots, device, bf16)
        loss.backward()
        optimiser.step()
        return loss

    queue.put(timing(step, steps, batch_size, device))


def measure_air(config: str, device: str, batch_size: int, steps: int, threads: int, queue) -> None:
    """One AIR run in its own process; puts a result dict on ``queue``."""
    from perception import AIR

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = AIR(**init_args(AIR_CONFIGS[config])).to(device)
    image = torch.rand(batch_size, *model.image_shape, device=device)  # every step runs all N glimpses anyway
    optimiser = model.configure_optimizers()

    def step() -> None:
        optimiser.zero_grad(set_to_none=True)
        model.elbo(image, 0)[0].loss.backward()
        optimiser.step()

    queue.put(timing(step, steps, batch_size, device))


def timing(step, steps: int, batch_size: int, device: str) -> dict[str, float]:
    """Images per second (median step), peak memory and warm-up time of ``steps`` calls of ``step``."""
    start = time.perf_counter()
    for _ in range(2):  # warm-up (and compilation)
        step()
    warmup_s = time.perf_counter() - start
    if device == "cuda":
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    times = []  # s per step; the median resists other processes' bursts on a shared machine
    for _ in range(steps):
        start = time.perf_counter()
        step()
        if device == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    elapsed = steps * sorted(times)[len(times) // 2]
    peak = torch.cuda.max_memory_allocated() / 2**20 if device == "cuda" else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"images_per_s": steps * batch_size / elapsed, "peak_mib": peak, "warmup_s": warmup_s}


def agreement(config: str, device: str, batch_size: int, bf16: bool) -> tuple[float, float]:
    """Relative difference of the loss and of the whole gradient between the baseline and the optimised model."""
    torch.manual_seed(0)
    a = model_args(config)
    optimised = project_model(a, device, compile_model=True)
    eager = EagerSlotAutoEncoder(a).to(device)
    missing, _ = eager.load_state_dict(optimised.state_dict(), strict=False)
    if missing:
        raise RuntimeError(f"baseline parameters not in the project's model: {missing}")
    image = torch.rand(batch_size, 3, *a["resolution"], device=device)
    slots = torch.randn(batch_size, a["num_slots"], a["slot_dim"], device=device)
    losses, grads = [], []
    for variant, model in (("eager", eager), ("optimised", optimised)):
        model.zero_grad()
        loss = loss_fn(variant, model, image, slots, device, bf16)
        loss.backward()
        losses.append(loss.detach())
        grads.append({n: p.grad for n, p in model.named_parameters() if p.grad is not None})
    loss_diff = float((losses[0] - losses[1]).abs() / losses[0].abs())
    # relative to the whole gradient: some parameters' gradients are exactly zero in theory (e.g. the bias of
    # the LayerNorm before the queries: softmax over slots cancels it), and rounding noise must not count there
    shared = [n for n in grads[1] if n in grads[0]]
    total = torch.cat([grads[0][n].flatten() for n in shared]).norm()
    grad_diff = float(torch.cat([(grads[0][n] - grads[1][n]).flatten() for n in shared]).norm() / total)
    return loss_diff, grad_diff


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu", choices=("cpu", "cuda"))
    parser.add_argument("--configs", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--air", nargs="*", default=[], choices=list(AIR_CONFIGS), help="AIR configs to time too")
    parser.add_argument("--batch-size", type=int, default=None, help="default: 64 on cuda, 16 on cpu")
    parser.add_argument("--steps", type=int, default=None, help="timed steps (default: 30 on cuda, 7 on cpu)")
    parser.add_argument("--bf16", choices=("auto", "on", "off"), default="auto",
                        help="bf16 autocast of the optimised model: auto = where the device computes bf16 natively")


def run(args: argparse.Namespace) -> list[dict]:
    bf16 = native_bf16(args.device) if args.bf16 == "auto" else args.bf16 == "on"
    batch_size = args.batch_size or (64 if args.device == "cuda" else 16)
    steps = args.steps or (30 if args.device == "cuda" else 7)
    ctx = mp.get_context("spawn")

    def in_process(target, *target_args) -> dict[str, float]:
        """A fresh process per measurement, so its peak memory is its own."""
        queue = ctx.Queue()
        proc = ctx.Process(target=target, args=(*target_args, args.device, batch_size, steps, args.threads, queue))
        proc.start()
        result = queue.get()
        proc.join()
        return result

    print(f"device={args.device} batch={batch_size} steps={steps} threads={args.threads} bf16={bf16} torch={torch.__version__}")
    rows = []
    for config in args.configs:
        loss_diff, grad_diff = agreement(config, args.device, min(batch_size, 8), bf16)
        results = {variant: in_process(measure, config, variant, bf16) for variant in ("eager", "optimised")}
        speedup = results["optimised"]["images_per_s"] / results["eager"]["images_per_s"]
        print(f"{config:<16} speed-up x{speedup:.2f}; loss rel. diff {loss_diff:.1e}, gradient rel. diff {grad_diff:.1e}")
        rows += [{"config": config, "variant": variant, **r, "bf16": bf16 and variant == "optimised"}
                 for variant, r in results.items()]
        rows[-1] |= {"speed_up": speedup, "loss_rel_diff": loss_diff, "grad_rel_diff": grad_diff}
    for config in args.air:
        rows.append({"config": config, "variant": "AIR", **in_process(measure_air, config)})
    return rows
