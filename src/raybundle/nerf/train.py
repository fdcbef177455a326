"""Training a radiance field: Adam with an exponentially decaying learning rate, a fixed seed, a time budget or a
step count, held-out evaluation on a training-time clock, checkpoints and resume.

The clock that ``max_minutes`` and the curve's ``minutes`` count is training time only: it is paused while the
held-out views are rendered, so that evaluating more often does not shorten training. Each batch draws a fixed
number of rays at random over every training pixel; for ``grid``, the number of rays follows the samples the
occupancy grid leaves per ray so that each step evaluates about ``batch_samples`` points (Instant-NGP's rule).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from raybundle.nerf.data import NerfDataset
from raybundle.nerf.models import FieldConfig, make_field

__all__ = [
    "NonFiniteLossError",
    "TrainOptions",
    "TrainResult",
    "evaluate_views",
    "load_checkpoint",
    "render_image",
    "resolve_device",
    "train",
]

log = logging.getLogger(__name__)


class NonFiniteLossError(RuntimeError):
    """Training produced a NaN or infinite loss; the last good checkpoint is kept."""


@dataclass
class TrainOptions:
    """steps: stop after this many (None: no limit); max_minutes: stop after this much training time (None: no
    limit; one of the two is needed). lr, lr_final: Adam's rate at the start and (exponential decay) the end.
    batch_rays: rays per step (tiny, nerf; grid's first steps); batch_samples: grid's points per step.
    eval_minutes: training-time marks at which the held-out views are evaluated (plus the end). eval_views: at
    most this many held-out views per evaluation (None: all). occupancy_every: grid's occupancy refresh period.
    checkpoint_minutes: wall minutes between checkpoints. seed, threads (None: torch's default), device.
    precision: "float32" or "bfloat16" (the training forward under ``torch.autocast``: the MLPs' matrix products
    in bfloat16; the hash table, the optimizer, compositing and evaluation stay float32). compile: torch.compile
    the MLPs (dynamic shapes: the number of samples changes every step), compiled before the clock starts.
    """

    steps: int | None = None
    max_minutes: float | None = None
    lr: float | None = None
    lr_final: float | None = None
    batch_rays: int = 1024
    batch_samples: int = 1 << 15
    eval_minutes: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0, 20.0)
    eval_every_steps: int | None = None
    eval_views: int | None = None
    occupancy_every: int = 16
    checkpoint_minutes: float = 2.0
    seed: int = 0
    threads: int | None = None
    device: str = "cpu"
    precision: str = "float32"
    compile: bool = False


@dataclass
class TrainResult:
    """steps, minutes (training time), the curve [{step, minutes, loss, train_psnr, psnr?, ssim?}], the last
    held-out psnr / ssim (None without held-out views), stop_reason, the checkpoint path, peak RSS in MB."""

    steps: int
    minutes: float
    curve: list[dict] = field(default_factory=list)
    psnr: float | None = None
    ssim: float | None = None
    stop_reason: str = ""
    checkpoint: str = ""
    peak_rss_mb: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


_DEFAULT_LR = {"grid": (1e-2, 1e-3), "nerf": (5e-4, 5e-5), "tiny": (5e-4, 5e-5)}


def resolve_device(name: str) -> torch.device:
    """``auto``: CUDA when torch sees a GPU, else the CPU. ValueError for ``cuda`` without one."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: torch sees no CUDA GPU (this torch build or this machine has none)")
    if name not in ("cpu", "cuda"):
        raise ValueError(f"unknown device {name!r}; choose auto, cpu or cuda")
    return torch.device(name)


def peak_rss_mb() -> float:
    import resource
    import sys

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1 << 20) if sys.platform == "darwin" else peak / 1024.0


def psnr_of(mse: float) -> float:
    return float(-10.0 * math.log10(max(mse, 1e-12)))


def render_chunk(field, samples_per_chunk: int = 1 << 19) -> int:
    """Rays per rendering chunk: about ``samples_per_chunk`` samples. A ray of ``nerf`` has 64 + 192 samples through
    256-wide layers, so 2^14 rays would hold several GB of activations; the grid's marched rays have tens."""
    cfg = getattr(field, "cfg", None)
    if cfg is None or cfg.method == "grid":
        return 1 << 14
    per_ray = cfg.coarse_samples + (cfg.coarse_samples + cfg.fine_samples if cfg.fine_samples else 0)
    return max(256, samples_per_chunk // per_ray)


@torch.no_grad()
def render_image(
    field, camera, cam_from_scene, background, device, chunk: int | None = None, near: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(colour (H, W, 3) float32 in [0, 1], depth (H, W) float32) of one view, ``chunk`` rays at a time
    (default ``render_chunk(field)``)."""
    from raybundle.nerf.data import pixel_rays

    chunk = chunk or render_chunk(field)

    o, d = pixel_rays(camera, cam_from_scene)
    o = torch.from_numpy(o.astype(np.float32)).to(device)
    d = torch.from_numpy(d.astype(np.float32)).to(device)
    bg = torch.tensor(background, dtype=torch.float32, device=device)
    colors, depths = [], []
    for i in range(0, len(o), chunk):
        out = field.render(o[i : i + chunk], d[i : i + chunk], bg, train=False, near=near)
        colors.append(out["color"].clamp(0, 1))
        depths.append(out["depth"])
    h, w = camera.height, camera.width
    return (torch.cat(colors).reshape(h, w, 3).cpu().numpy(), torch.cat(depths).reshape(h, w).cpu().numpy())


def evaluate_views(field, ds: NerfDataset, device, views: int | None = None) -> dict:
    """PSNR and SSIM (scikit-image's ``structural_similarity``, data_range 1, over the colour channels) of the
    rendered views of ``ds`` against its images: {"views": [{name, psnr, ssim}], "psnr": mean, "ssim": mean}."""
    from skimage.metrics import structural_similarity

    field.eval()
    idx = range(len(ds)) if views is None else np.linspace(0, len(ds) - 1, min(views, len(ds))).round().astype(int)
    per_view = []
    for i in idx:
        img, _ = render_image(field, ds.cameras[i], ds.cam_from_scene[i], ds.background, device, near=ds.near * 0)
        gt = ds.images[i]
        mse = float(np.mean((img - gt) ** 2))
        ssim = float(structural_similarity(img, gt, data_range=1.0, channel_axis=-1))
        per_view.append({"name": ds.names[i], "psnr": psnr_of(mse), "ssim": ssim})
    field.train()
    return {
        "views": per_view,
        "psnr": float(np.mean([v["psnr"] for v in per_view])),
        "ssim": float(np.mean([v["ssim"] for v in per_view])),
    }


def _optimizer(field, method: str, lr: float) -> torch.optim.Optimizer:
    if method == "grid":
        # Instant-NGP: Adam β2 0.99, ε 1e-15; weight decay on the MLPs only (1e-6). Every parameter that is not the
        # hash table is an MLP weight: listing the MLPs by name once left the colour MLP's first layer (color_geo,
        # color_dir) out of the optimizer, untrained.
        table = field.encoding.table
        groups = [
            {"params": [table], "weight_decay": 0.0},
            {"params": [p for p in field.parameters() if p is not table], "weight_decay": 1e-6},
        ]
        return torch.optim.Adam(groups, lr=lr, betas=(0.9, 0.99), eps=1e-15)
    return torch.optim.Adam(field.parameters(), lr=lr, betas=(0.9, 0.999), eps=1e-7)


@contextlib.contextmanager
def _keep_sigint():
    """Restore the SIGINT handler on the way out: torch.compile's worker pool sets SIGINT to ignored while it
    starts and leaves it so, after which Ctrl-C would no longer stop training (nor the processes started later)."""
    import signal
    import threading

    main = threading.current_thread() is threading.main_thread()
    before = signal.getsignal(signal.SIGINT) if main else None
    try:
        yield
    finally:
        if main and before is not None and signal.getsignal(signal.SIGINT) is not before:
            signal.signal(signal.SIGINT, before)


def _compile_mlps(field) -> None:
    """torch.compile each MLP of ``field`` in place (``Module.compile`` keeps the state-dict keys, so checkpoints
    load without it); the hash encoding and the marching are numba and stay outside the graphs."""
    nets = [getattr(field, n, None) for n in ("density_net", "color_net", "coarse", "fine")]
    for net in nets:
        if net is not None:
            net.compile(dynamic=True)


def save_checkpoint(path: str, field, opt, cfg: FieldConfig, state: dict, meta: dict) -> None:
    """Write the model, optimizer, RNG state and progress to ``path`` atomically (a temporary file renamed)."""
    from raybundle.io.atomic import atomic_write

    payload = {
        "config": cfg.to_dict(),
        "model": field.state_dict(),
        "optimizer": opt.state_dict(),
        "state": state,
        "meta": meta,
    }
    if hasattr(field, "occupancy"):
        payload["occupancy"] = field.occupancy.state_dict()
    with atomic_write(path, "wb") as fh:
        torch.save(payload, fh)


def load_checkpoint(path: str, device: torch.device | str = "cpu"):
    """(field, config, payload) of a checkpoint written by ``train``. InputError for an unreadable file."""
    from raybundle.errors import InputError, MissingInputError

    if not os.path.isfile(path):
        raise MissingInputError(path, "no checkpoint here (train a run first)")
    try:
        payload = torch.load(path, map_location=device, weights_only=False)
        cfg = FieldConfig(**payload["config"])
        field = make_field(cfg).to(device)
        field.load_state_dict(payload["model"])
    except (RuntimeError, KeyError, TypeError, ValueError, EOFError) as exc:
        raise InputError(path, f"not a raybundle nerf checkpoint ({exc})") from None
    if "occupancy" in payload:
        field.occupancy.load_state_dict(payload["occupancy"])
    return field, cfg, payload


def train(
    train_ds: NerfDataset,
    cfg: FieldConfig,
    options: TrainOptions,
    held_out: NerfDataset | None = None,
    checkpoint: str | None = None,
    resume: bool = False,
    progress: Callable[[int, dict], None] | None = None,
    meta: dict | None = None,
) -> TrainResult:
    """Train a field of ``cfg`` on ``train_ds``; evaluate ``held_out`` at the ``eval_minutes`` marks.

    checkpoint: file written every ``checkpoint_minutes`` and at the end (and read back when ``resume``).
    progress(step, {"loss", "psnr", "minutes", "fraction"}) is called every few steps. meta: stored in the
    checkpoint beside the method (what eval / render need of the data: box, camera, poses). Raises
    NonFiniteLossError when the loss is not finite, leaving the last good checkpoint on disk.
    """
    if options.steps is None and options.max_minutes is None:
        raise ValueError("give steps or max_minutes")
    device = torch.device(options.device) if isinstance(options.device, str) else options.device
    if options.device == "auto":
        device = resolve_device("auto")
    if options.threads is not None:
        torch.set_num_threads(int(options.threads))
        import numba

        numba.set_num_threads(min(int(options.threads), numba.config.NUMBA_NUM_THREADS))
    torch.manual_seed(options.seed)
    gen = torch.Generator().manual_seed(options.seed)
    lr0, lr1 = _DEFAULT_LR[cfg.method]
    lr0 = options.lr or lr0
    lr1 = options.lr_final or lr1
    field = make_field(cfg).to(device)
    opt = _optimizer(field, cfg.method, lr0)
    o, d, rgb = (torch.from_numpy(a).to(device) for a in train_ds.rays())
    bg = torch.tensor(train_ds.background, dtype=torch.float32, device=device)
    result = TrainResult(steps=0, minutes=0.0)
    step, train_seconds, rays_per_step = 0, 0.0, min(options.batch_rays, len(o))
    if resume and checkpoint and os.path.isfile(checkpoint):
        field, _, payload = load_checkpoint(checkpoint, device)
        opt = _optimizer(field, cfg.method, lr0)
        opt.load_state_dict(payload["optimizer"])
        st = payload["state"]
        step, train_seconds = int(st["step"]), float(st["train_seconds"])
        result.curve = list(st.get("curve", []))
        gen.set_state(st["generator"])
        torch.set_rng_state(st["torch_rng"])
        rays_per_step = int(st.get("rays_per_step", rays_per_step))
        log.info("resumed %s at step %d (%.1f training minutes)", checkpoint, step, train_seconds / 60)
    done_marks = {c.get("mark") for c in result.curve if "mark" in c}
    marks = sorted(m for m in options.eval_minutes if options.max_minutes is None or m <= options.max_minutes)
    last_ckpt = time.perf_counter()
    loss_ema, stop_reason = None, ""

    def budget_fraction() -> float:
        fr = []
        if options.steps:
            fr.append(step / options.steps)
        if options.max_minutes:
            fr.append(train_seconds / (60.0 * options.max_minutes))
        return min(1.0, max(fr))

    def evaluate(mark=None) -> None:
        if held_out is None:
            return
        ev = evaluate_views(field, held_out, device, options.eval_views)
        entry = {
            "step": step,
            "minutes": train_seconds / 60.0,
            "loss": loss_ema,
            "psnr": ev["psnr"],
            "ssim": ev["ssim"],
            "load": os.getloadavg()[0],
        }
        if mark is not None:
            entry["mark"] = mark
        result.curve.append(entry)
        result.psnr, result.ssim = ev["psnr"], ev["ssim"]
        log.info(
            "step %d, %.2f training minutes: held-out PSNR %.2f dB, SSIM %.4f",
            step,
            entry["minutes"],
            ev["psnr"],
            ev["ssim"],
        )

    def state() -> dict:
        return {
            "step": step,
            "train_seconds": train_seconds,
            "curve": result.curve,
            "generator": gen.get_state(),
            "torch_rng": torch.get_rng_state(),
            "rays_per_step": rays_per_step,
        }

    field.train()
    if options.precision not in ("float32", "bfloat16"):
        raise ValueError(f"precision {options.precision!r}: choose float32 or bfloat16")
    if options.compile:
        _compile_mlps(field)

    def autocast():
        return torch.autocast(device.type, dtype=torch.bfloat16, enabled=options.precision == "bfloat16")

    # Compile (or load from numba's cache) the kernels before the clock starts: one small forward and backward
    # (torch.compile's first graphs too; with dynamic shapes they serve every later batch).
    with _keep_sigint():
        for n_warm in (8, 256) if options.compile else (8,):
            with autocast():
                warm = field.render(o[:n_warm], d[:n_warm], bg, train=True, generator=torch.Generator().manual_seed(1))
            warm["color"].float().sum().backward()
    opt.zero_grad(set_to_none=True)
    while True:
        frac = budget_fraction()
        if frac >= 1.0:
            stop_reason = "steps" if options.steps and step >= options.steps else "time"
            break
        t_start = time.perf_counter()
        lr = lr0 * (lr1 / lr0) ** frac
        for g in opt.param_groups:
            g["lr"] = lr
        if cfg.method == "grid" and step % options.occupancy_every == 0:
            # Instant-NGP waits 256 steps before pruning; before then the untrained density says nothing.
            if step >= 16:
                field.update_occupancy(gen)
        sel = torch.randint(0, len(o), (rays_per_step,), generator=gen).to(device)
        with autocast():
            out = field.render(o[sel], d[sel], bg, train=True, generator=gen)
        loss = torch.mean((out["color"].float() - rgb[sel]) ** 2)
        if "coarse_color" in out:
            loss = loss + torch.mean((out["coarse_color"].float() - rgb[sel]) ** 2)
        if not torch.isfinite(loss):
            # The checkpoint on disk is from the last good step: leave it as it is.
            raise NonFiniteLossError(
                f"the loss became {loss.item()} at step {step}; stopped, last good checkpoint kept"
            )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if cfg.method == "grid" and out["samples"]:
            per_ray = out["samples"] / rays_per_step
            rays_per_step = int(np.clip(options.batch_samples / max(per_ray, 1.0), 256, 1 << 16))
        step += 1
        lv = float(loss.item())
        loss_ema = lv if loss_ema is None else 0.9 * loss_ema + 0.1 * lv
        train_seconds += time.perf_counter() - t_start
        if progress is not None and step % 10 == 0:
            progress(
                step,
                {
                    "loss": loss_ema,
                    "psnr": psnr_of(loss_ema),
                    "minutes": train_seconds / 60.0,
                    "fraction": budget_fraction(),
                },
            )
        for m in marks:
            if m not in done_marks and train_seconds >= 60.0 * m:
                done_marks.add(m)
                evaluate(m)
        if options.eval_every_steps and step % options.eval_every_steps == 0:
            evaluate()
        if checkpoint and time.perf_counter() - last_ckpt > 60.0 * options.checkpoint_minutes:
            save_checkpoint(checkpoint, field, opt, cfg, state(), {"method": cfg.method, **(meta or {})})
            last_ckpt = time.perf_counter()
    if held_out is not None and (not result.curve or result.curve[-1]["step"] != step):
        evaluate("end")
    result.steps, result.minutes, result.stop_reason = step, train_seconds / 60.0, stop_reason
    result.peak_rss_mb = peak_rss_mb()
    if checkpoint:
        save_checkpoint(checkpoint, field, opt, cfg, state(), {"method": cfg.method, **(meta or {})})
        result.checkpoint = checkpoint
    result.field = field  # type: ignore[attr-defined]  # the trained module, for callers that go on rendering
    return result
