"""LSTM force predictor, the baseline the thesis rejected for real time (5.0.1, 6.2.3, table 6.2).

Optional: needs PyTorch (CPU), imported only here and only when used; see docs/estimation.md
for the install. A model maps the recent history of (q m, q̇ m/s) to the RFOB force f̂ (N):
stacked LSTM layers (5.0.1's gates; PyTorch's two bias vectors per layer), then a tanh dense
layer and a linear output. The six architectures have exactly the trainable-parameter counts
of table 6.2 (49 … 19 517; the thesis does not give its layer structures, so these are ours).

Data (thesis 6.2.3.2): every bag of a data set folder, decimated to `rate_hz`; the first 80 %
of each recording trains, the last 20 % tests. Training: random windows of `window_s` from
the training parts, zero initial state, MSE on normalised force after a burn-in, Adam,
`epochs` passes (100 in the thesis). Test: each recording is run through the model statefully
from its start, and the prediction error is scored on its test part only. The same is done for
spring_damper + rls (`EnvironmentEstimator`, full rate, the rendered force F(θ̂, φ) taken
before each sample's update), so both are scored on the same samples against the same f̂.
Inference cost: one recurrent step of batch 1 with carried state, one thread, no gradient.
"""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample

from teleop_bringup.comparison import bags_of, load
from teleop_bringup.estimate import EstimateConfig

FloatArray = npt.NDArray[np.float64]

TORCH_VERSION = "2.13.0"
"""The PyTorch version the baseline was written and run against."""


@dataclass(frozen=True)
class Architecture:
    """LSTM layer widths, then one tanh dense layer of `dense` units, then a linear output."""

    lstm: tuple[int, ...]
    dense: int
    inputs: int = 2

    @property
    def parameter_count(self) -> int:
        """Trainable parameters: 4h(d + h + 2) per LSTM layer, then the two dense layers."""
        count, d = 0, self.inputs
        for h in self.lstm:
            count += 4 * h * (d + h + 2)
            d = h
        return count + (d + 1) * self.dense + self.dense + 1


TABLE_6_2: dict[int, Architecture] = {
    1: Architecture((1, 1), 4),
    2: Architecture((2,), 4),
    3: Architecture((2, 2), 5),
    4: Architecture((8, 8), 44),
    5: Architecture((33,), 8),
    6: Architecture((39, 39), 8),
}
"""Table 6.2's models by number: 49, 65, 117, 1401, 5165, 19517 trainable parameters."""


def require_torch() -> Any:
    """The torch module, or ConfigError saying how to install it."""
    try:
        return importlib.import_module("torch")
    except ImportError:
        raise ConfigError(
            f"the LSTM baseline needs PyTorch: pip install torch=={TORCH_VERSION} "
            "(CPU; see docs/estimation.md and requirements-lstm.txt)"
        ) from None


@dataclass(frozen=True)
class LstmSettings:
    """Training and evaluation settings (SI units)."""

    models: tuple[int, ...] = tuple(TABLE_6_2)
    epochs: int = 100
    rate_hz: float = 500.0
    window_s: float = 0.5
    burn_in_s: float = 0.1
    batch: int = 32
    learning_rate: float = 5e-3
    train_fraction: float = 0.8
    seed: int = 1
    timing_steps: int = 2000

    def check(self) -> None:
        """ConfigError naming the first bad setting."""
        unknown = [m for m in self.models if m not in TABLE_6_2]
        if unknown:
            raise ConfigError(f"unknown LSTM model {unknown[0]}; table 6.2 has 1-6")
        if self.epochs < 1 or self.batch < 1 or self.timing_steps < 1:
            raise ConfigError("epochs, batch and timing_steps must be ≥ 1")
        if not (0.0 < self.train_fraction < 1.0):
            raise ConfigError(f"train_fraction must be in (0, 1), got {self.train_fraction}")
        if not (self.rate_hz > 0.0 and self.window_s > self.burn_in_s >= 0.0
                and self.learning_rate > 0.0):
            raise ConfigError("need rate_hz > 0, window_s > burn_in_s ≥ 0, learning_rate > 0")


@dataclass
class Recording:
    """One bag at full rate, its decimated series, and where its test part starts."""

    name: str
    full: tuple[FloatArray, FloatArray, FloatArray, FloatArray]
    """stamp s, q m, q̇ m/s, f̂ N at the bag's rate."""
    stride: int
    split: int
    """First test index in the decimated series."""

    def series(self) -> FloatArray:
        """Decimated (q, q̇, f̂), shape (n, 3)."""
        _, q, v, f = self.full
        return np.column_stack((q[::self.stride], v[::self.stride], f[::self.stride]))


def load_recordings(folder: Path, settings: LstmSettings, topic: str) -> list[Recording]:
    """Every bag of `folder`, with the 80/20 split of its decimated series."""
    out = []
    for path in bags_of(folder):
        data = load(path, topic)
        if len(data.stamp) < 4:
            continue
        dt = float(np.median(np.diff(data.stamp)))
        stride = max(1, round(1.0 / (settings.rate_hz * dt)))
        n = len(range(0, len(data.stamp), stride))
        out.append(Recording(path.name, (data.stamp, data.position, data.velocity,
                                         data.effort), stride,
                             int(settings.train_fraction * n)))
    if not out:
        raise ConfigError(f"{folder}: no recording long enough for the LSTM baseline")
    return out


@dataclass
class ModelScore:
    """One table 6.2 model after training."""

    number: int
    parameters: int
    train_rmse_n: float
    test_rmse_n: float
    test_r2: float
    step_us: float
    train_s: float
    losses: list[float] = field(default_factory=list)


@dataclass
class BaselineReport:
    """Table 6.2 with the RLS reference on the same test samples."""

    models: list[ModelScore]
    rls_test_rmse_n: float
    rls_test_r2: float
    rls_step_us: float
    test_samples: int
    train_samples: int
    settings: LstmSettings

    def to_json(self) -> dict[str, Any]:
        """JSON-ready summary (no loss curves)."""
        return {
            "models": [{k: v for k, v in vars(m).items() if k != "losses"}
                       for m in self.models],
            "rls": {"test_rmse_n": self.rls_test_rmse_n, "test_r2": self.rls_test_r2,
                    "step_us": self.rls_step_us},
            "test_samples": self.test_samples,
            "train_samples": self.train_samples,
        }


def _network(torch: Any, arch: Architecture) -> Any:
    nn = torch.nn

    class ForcePredictor(nn.Module):  # type: ignore[misc,name-defined]
        def __init__(self) -> None:
            super().__init__()
            self.layers = nn.ModuleList()
            d = arch.inputs
            for h in arch.lstm:
                self.layers.append(nn.LSTM(d, h, batch_first=True))
                d = h
            self.dense = nn.Linear(d, arch.dense)
            self.out = nn.Linear(arch.dense, 1)

        def forward(self, x: Any, state: list[Any] | None = None) -> tuple[Any, list[Any]]:
            new_state = []
            for i, layer in enumerate(self.layers):
                x, s = layer(x, None if state is None else state[i])
                new_state.append(s)
            return self.out(torch.tanh(self.dense(x))).squeeze(-1), new_state

    return ForcePredictor()


def _r2(error: FloatArray, target: FloatArray) -> float:
    sst = float(np.sum((target - target.mean()) ** 2))
    return 1.0 - float(error @ error) / sst if sst > 0.0 else math.nan


def _rms(error: FloatArray) -> float:
    return float(np.sqrt(np.mean(error * error))) if error.size else math.nan


def _train(torch: Any, arch: Architecture, recordings: list[Recording], norm: FloatArray,
           settings: LstmSettings, rng: np.random.Generator) -> tuple[Any, list[float], float]:
    window = max(2, round(settings.window_s * settings.rate_hz))
    burn = round(settings.burn_in_s * settings.rate_hz)
    series = [(r.series() - norm[0]) / norm[1] for r in recordings]
    starts = [(i, s) for i, (r, x) in enumerate(zip(recordings, series, strict=True))
              for s in range(0, r.split - window + 1, window)]
    if not starts:
        raise ConfigError(f"no training window of {settings.window_s} s fits the recordings")
    model = _network(torch, arch)
    optimiser = torch.optim.Adam(model.parameters(), lr=settings.learning_rate)
    losses = []
    begin = time.perf_counter()
    for _ in range(settings.epochs):
        order = rng.permutation(len(starts))
        total = 0.0
        for b in range(0, len(order), settings.batch):
            picks = [starts[j] for j in order[b:b + settings.batch]]
            block = np.stack([series[i][s:s + window] for i, s in picks])
            x = torch.as_tensor(block[:, :, :2], dtype=torch.float32)
            y = torch.as_tensor(block[:, burn:, 2], dtype=torch.float32)
            prediction, _ = model(x)
            loss = torch.mean((prediction[:, burn:] - y) ** 2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(picks)
        losses.append(total / len(starts))
    return model, losses, time.perf_counter() - begin


def _predict(torch: Any, model: Any, recording: Recording, norm: FloatArray) -> FloatArray:
    x = (recording.series() - norm[0]) / norm[1]
    with torch.no_grad():
        out, _ = model(torch.as_tensor(x[None, :, :2], dtype=torch.float32))
    prediction: FloatArray = out[0].numpy().astype(float) * norm[1, 2] + norm[0, 2]
    return prediction


def _step_cost(torch: Any, model: Any, steps: int) -> float:
    x = torch.zeros((1, 1, 2))
    with torch.no_grad():
        _, state = model(x)
        start = time.perf_counter()
        for _ in range(steps):
            _, state = model(x, state)
        return (time.perf_counter() - start) / steps * 1e6


def _rls_predictions(recording: Recording, config: EstimateConfig) -> tuple[FloatArray, float]:
    """Rendered force before each sample's update, on the decimated grid; µs per update."""
    est = config.build()
    t, q, v, f = (a.tolist() for a in recording.full)
    out = []
    stride = recording.stride
    step = est.step
    start = time.perf_counter()
    for i, sample in enumerate(zip(t, q, v, f, strict=True)):
        if i % stride == 0:
            out.append(est.predicted_force(JointSample(*sample)))
        step(*sample)
    return np.asarray(out), (time.perf_counter() - start) / len(t) * 1e6


def lstm_baseline(
    folder: Path, settings: LstmSettings, config: EstimateConfig | None = None
) -> BaselineReport:
    """Train and score the table 6.2 models on the bags of `folder`, and RLS on the same data."""
    settings.check()
    torch = require_torch()
    torch.manual_seed(settings.seed)
    torch.set_num_threads(1)
    config = config or EstimateConfig()
    recordings = load_recordings(folder, settings, config.topic)
    train = np.vstack([r.series()[:r.split] for r in recordings])
    norm = np.vstack((train.mean(axis=0), np.maximum(train.std(axis=0), 1e-12)))
    targets = [r.series()[:, 2] for r in recordings]
    test_target = np.concatenate([y[r.split:] for r, y in zip(recordings, targets, strict=True)])
    rls_error, rls_costs = [], []
    for r, y in zip(recordings, targets, strict=True):
        prediction, cost = _rls_predictions(r, config)
        rls_error.append(prediction[r.split:] - y[r.split:])
        rls_costs.append(cost)
    rls_err = np.concatenate(rls_error)
    rng = np.random.default_rng(settings.seed)
    scores = []
    for number in settings.models:
        arch = TABLE_6_2[number]
        model, losses, train_s = _train(torch, arch, recordings, norm, settings, rng)
        count = sum(p.numel() for p in model.parameters() if p.requires_grad)
        predictions = [_predict(torch, model, r, norm) for r in recordings]
        test_err = np.concatenate([p[r.split:] - y[r.split:]
                                   for p, r, y in zip(predictions, recordings, targets,
                                                      strict=True)])
        train_err = np.concatenate([p[:r.split] - y[:r.split]
                                    for p, r, y in zip(predictions, recordings, targets,
                                                       strict=True)])
        scores.append(ModelScore(
            number=number, parameters=int(count), train_rmse_n=_rms(train_err),
            test_rmse_n=_rms(test_err), test_r2=_r2(test_err, test_target),
            step_us=_step_cost(torch, model, settings.timing_steps), train_s=train_s,
            losses=losses,
        ))
    return BaselineReport(
        models=scores,
        rls_test_rmse_n=_rms(rls_err),
        rls_test_r2=_r2(rls_err, test_target),
        rls_step_us=float(np.median(rls_costs)),
        test_samples=int(test_target.size),
        train_samples=len(train),
        settings=settings,
    )


def format_lstm_table(report: BaselineReport) -> str:
    """Table 6.2 with accuracy and per-step cost, RLS last."""
    s = report.settings
    lines = [
        f"LSTM baseline (table 6.2): {report.train_samples} training / {report.test_samples} "
        f"test samples at {s.rate_hz:g} Hz, {s.epochs} epochs, windows of {s.window_s:g} s",
        f"{'model':>5s} {'params':>7s} {'train rms N':>11s} {'test rms N':>10s} {'test R²':>8s} "
        f"{'µs/step':>8s} {'train s':>8s}",
    ]
    for m in report.models:
        lines.append(f"{m.number:5d} {m.parameters:7d} {m.train_rmse_n:11.4f} "
                     f"{m.test_rmse_n:10.4f} {m.test_r2:8.4f} {m.step_us:8.1f} "
                     f"{m.train_s:8.1f}")
    lines.append(f"{'RLS':>5s} {2:7d} {'':>11s} {report.rls_test_rmse_n:10.4f} "
                 f"{report.rls_test_r2:8.4f} {report.rls_step_us:8.1f} {'-':>8s}")
    lines.append("RLS: spring_damper + rls online over the whole recording (no training), "
                 "scored on the same test samples;\nµs/step: one recurrent step (batch 1, one "
                 "thread) or one EnvironmentEstimator.update.")
    return "\n".join(lines)


def parameter_counts(numbers: Sequence[int] = tuple(TABLE_6_2)) -> dict[int, int]:
    """Trainable parameters of the table 6.2 models, from the architectures (no torch)."""
    return {n: TABLE_6_2[n].parameter_count for n in numbers}
