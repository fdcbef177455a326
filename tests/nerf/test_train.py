"""raybundle.nerf.train: a short training on the downscaled lego subset beats a fixed held-out PSNR, resume
continues exactly where a run stopped, and a non-finite loss stops cleanly with the last good checkpoint kept."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from raybundle.nerf.data import DataOptions, load_transforms  # noqa: E402
from raybundle.nerf.models import FieldConfig  # noqa: E402
from raybundle.nerf.train import NonFiniteLossError, TrainOptions, load_checkpoint, train  # noqa: E402


@pytest.fixture(scope="module")
def lego25(test_data):
    return load_transforms(str(test_data / "lego_tiny"), DataOptions(downscale=4)).split(8)


def _opts(steps, **kw):
    return TrainOptions(steps=steps, batch_samples=4096, eval_minutes=(), threads=2, **kw)


def test_short_grid_training_beats_a_fixed_psnr(lego25):
    train_ds, held = lego25
    result = train(train_ds, FieldConfig.for_method("grid", 25), _opts(150), held)
    # A constant grey guess scores about 11 dB on these views; 150 steps of the grid reach about 20.
    mean_guess = float(np.mean((held.images - train_ds.images.mean()) ** 2))
    assert -10 * np.log10(mean_guess) < 13.0
    assert result.psnr > 18.0 and result.ssim > 0.6
    assert result.steps == 150 and result.stop_reason == "steps"
    assert result.curve[-1]["psnr"] == result.psnr


def test_resume_continues_exactly(lego25, tmp_path):
    train_ds, _ = lego25
    cfg = FieldConfig.for_method("grid", 25)
    # A constant learning rate, so that the schedule does not depend on the budget (12 then 24 against 24).
    lr = {"lr": 5e-3, "lr_final": 5e-3}
    straight = train(train_ds, cfg, _opts(24, **lr), checkpoint=str(tmp_path / "a.pt"))
    train(train_ds, cfg, _opts(12, **lr), checkpoint=str(tmp_path / "b.pt"))
    resumed = train(train_ds, cfg, _opts(24, **lr), checkpoint=str(tmp_path / "b.pt"), resume=True)
    assert resumed.steps == 24
    for (name, a), (_, b) in zip(straight.field.state_dict().items(), resumed.field.state_dict().items(), strict=True):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5, msg=name)
    _, cfg2, payload = load_checkpoint(str(tmp_path / "b.pt"))
    assert cfg2 == cfg and payload["state"]["step"] == 24


def test_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(lego25, tmp_path):
    train_ds, _ = lego25
    cfg = FieldConfig.for_method("grid", 25)
    ckpt = tmp_path / "run.pt"
    train(train_ds, cfg, _opts(4), checkpoint=str(ckpt))
    before = ckpt.read_bytes()
    bad = train_ds.subset(range(len(train_ds)))
    bad.images = np.full_like(bad.images, np.nan)
    with pytest.raises(NonFiniteLossError, match="at step 4"):
        train(bad, cfg, _opts(8), checkpoint=str(ckpt), resume=True)
    assert ckpt.read_bytes() == before


def test_bfloat16_training_learns_in_float32_weights(lego25):
    train_ds, held = lego25
    result = train(train_ds, FieldConfig.for_method("grid", 25), _opts(40, precision="bfloat16"), held)
    # The weights stay float32 (autocast casts the MLPs' inputs and weights per product); the field still learns.
    assert all(p.dtype == torch.float32 for p in result.field.parameters())
    assert result.psnr > 14.0 and result.steps == 40
    with pytest.raises(ValueError, match="precision 'half'"):
        train(train_ds, FieldConfig.for_method("grid", 25), _opts(1, precision="half"))


def _in_child(code: str, *args, env: dict | None = None) -> None:
    """Run ``code`` in a fresh Python with ``args`` in sys.argv[1:]; it must print "ok" last. Trainings whose memory
    (the 256-wide MLPs' activations) or side effects (torch.compile's worker pool and signal handling) would
    otherwise stay in the test process run here: tests/test_resources.py measures that process's peak RSS."""
    proc = subprocess.run(
        [sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, env={**os.environ, **(env or {})}
    )
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-3000:]


_COMPILED = """
import signal, sys, torch
from raybundle.nerf.data import DataOptions, load_transforms
from raybundle.nerf.models import FieldConfig
from raybundle.nerf.train import TrainOptions, load_checkpoint, train
handler = signal.getsignal(signal.SIGINT)  # ignored already where the test runs as a background job
train_ds, _ = load_transforms(sys.argv[1], DataOptions(downscale=4)).split(8)
cfg = FieldConfig.for_method("grid", 25)
opts = dict(steps=3, batch_samples=4096, eval_minutes=(), threads=2)
compiled = train(train_ds, cfg, TrainOptions(compile=True, **opts), checkpoint=sys.argv[2])
eager = train(train_ds, cfg, TrainOptions(**opts))
for (name, a), (_, b) in zip(compiled.field.state_dict().items(), eager.field.state_dict().items(), strict=True):
    torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-3, msg=name)
field, _, _ = load_checkpoint(sys.argv[2])
assert set(field.state_dict()) == set(eager.field.state_dict())
assert signal.getsignal(signal.SIGINT) == handler, (signal.getsignal(signal.SIGINT), handler)
print("ok")
"""


@pytest.mark.skipif(
    shutil.which("c++") is None and shutil.which("g++") is None,
    reason="torch.compile's CPU backend needs a C++ compiler",
)
def test_compiled_mlps_give_the_eager_field(test_data, tmp_path):
    # Same seed, same batches: the compiled graphs compute what the eager modules do (to float rounding), the
    # checkpoint's keys are the eager ones (it loads without compiling), and Ctrl-C still interrupts afterwards
    # (the compiler's worker pool leaves SIGINT ignored).
    _in_child(
        _COMPILED,
        test_data / "lego_tiny",
        tmp_path / "c.pt",
        env={"TORCHINDUCTOR_CACHE_DIR": str(tmp_path / "inductor")},
    )


_MLP_LEARNS = """
import sys
import numpy as np
from raybundle.nerf.data import DataOptions, load_transforms
from raybundle.nerf.models import FieldConfig
from raybundle.nerf.train import TrainOptions, train
train_ds, held = load_transforms(sys.argv[1], DataOptions(downscale=4)).split(8)
cfg = FieldConfig.for_method(sys.argv[2], 25)
cfg.coarse_samples, cfg.fine_samples = 32, (32 if sys.argv[2] == "nerf" else 0)
result = train(train_ds, cfg, TrainOptions(steps=25, batch_rays=256, eval_minutes=(), threads=2), held)
white = -10 * np.log10(float(np.mean((held.images - 1.0) ** 2)))
assert result.psnr > white + 1.0, (result.psnr, white)
print("ok")
"""


@pytest.mark.parametrize("method", ["tiny", "nerf"])
def test_the_mlp_fields_learn_from_the_first_steps(test_data, method):
    # An empty field renders the white background: about 10 dB here. A ReLU density that starts negative
    # everywhere stays there (no sample has weight, so nothing gets a gradient); this one leaves it.
    _in_child(_MLP_LEARNS, test_data / "lego_tiny", method)


@pytest.mark.parametrize("method", ["grid", "tiny", "nerf"])
def test_the_optimizer_holds_every_parameter_of_the_field(method):
    from raybundle.nerf.models import make_field
    from raybundle.nerf.train import _optimizer

    field = make_field(FieldConfig.for_method(method))
    optimizer = _optimizer(field, method, 1e-2)
    held = {id(p) for group in optimizer.param_groups for p in group["params"]}
    missing = [name for name, p in field.named_parameters() if id(p) not in held]
    assert not missing, missing  # grid once left its colour MLP's first layer (color_geo, color_dir) out
    assert sum(len(g["params"]) for g in optimizer.param_groups) == len(list(field.parameters()))
