"""Fitting a TDNN: least-squares (ridge) initialisation of the FIR layer, then `fit.train`.

A linear FIR of K ~ 1000 taps is a linear least-squares problem; its normal equations are
Toeplitz (the input's autocorrelation) and are solved by Levinson recursion in O(K^2)
(`scipy.linalg.solve_toeplitz`), the ridge strength chosen on validation. Gradient descent
through `fit.train` then trains the whole network (activation, output layer, extra units).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import scipy.linalg

from estimators import TDNN, Normaliser, TDNNConfig, r2, tdnn_config
from estimators.tdnn.config import FEATURES
from fit.training.loop import TrainReport, train


Record = tuple  # (x [n] speed rad/s, y [n] pressure Pa), aligned on one grid


@dataclasses.dataclass(frozen=True)
class TDNNFit:
    """What `fit_tdnn` did: the ridge chosen, validation R2 after the least-squares step and
    after gradient training (None when skipped), and the `fit.train` report."""

    ridge: float
    val_r2_least_squares: float
    val_r2: float
    train_report: TrainReport | None
    kept: str  # "trained" or "least_squares": which model came back


def _xcorr(a, b, n_lags, n_fft):
    """sum_j a[j] b[j - k] for k = 0..n_lags-1 (zero outside), by FFT."""
    return np.fft.irfft(np.fft.rfft(a, n_fft) * np.conj(np.fft.rfft(b, n_fft)), n_fft)[:n_lags]


def _gram(z, k):
    """Exact Gram matrix of the delay windows, G[i, j] = sum_{n=K-1}^{N-1} z[n-i] z[n-j], and
    the window column sums, in O(N log N + K^2).

    Row 0 is a cross-correlation (FFT); down each diagonal G[i+1, j+1] = G[i, j]
    - z[N-1-i] z[N-1-j] + z[K-2-i] z[K-2-j] (one window sample leaves, one enters).
    """
    n = z.size
    n_fft = 1 << (n + k).bit_length()
    tail = np.zeros(n)
    tail[k - 1 :] = z[k - 1 :]
    row0 = _xcorr(tail, z, k, n_fft)
    a = z[n - 1 - np.arange(k)]
    b = np.concatenate([z[k - 2 :: -1], [0.0]]) if k > 1 else np.zeros(1)
    corr = np.outer(a, a) - np.outer(b, b)
    g = np.empty((k, k))
    g[0] = row0
    for i in range(1, k):
        g[i, i:] = g[i - 1, i - 1 : -1] - corr[i - 1, i - 1 : -1]
    iu = np.triu_indices(k, 1)
    g[iu[1], iu[0]] = g[iu]
    csum = np.concatenate([[0.0], np.cumsum(z)])
    col = csum[n - np.arange(k)] - csum[k - 1 - np.arange(k)]  # sum_n z[n - i]
    return g, col


def _normal_equations(records, k, lead, xn, yn):
    """Centred normal equations of the windows (intercept eliminated): (G, c, mean window,
    mean target)."""
    g = np.zeros((k, k))
    c = np.zeros(k)
    col = np.zeros(k)
    usum = 0.0
    count = 0
    for x, y in records:
        z = (np.asarray(x, np.float64) - xn[0]) / xn[1]
        u = (np.asarray(y, np.float64) - yn[0]) / yn[1]
        n = z.size
        n_fft = 1 << (n + k).bit_length()
        # Target aligned to the window's newest sample j: uu[j] = u[j - lead] for valid j.
        uu = np.zeros(n)
        uu[k - 1 :] = u[k - 1 - lead : n - lead]
        gi, ci = _gram(z, k)
        g += gi
        col += ci
        c += _xcorr(uu, z, k, n_fft)
        usum += uu.sum()
        count += n - k + 1
    mu, ubar = col / count, usum / count
    return g - count * np.outer(mu, mu), c - count * mu * ubar, mu, ubar


def _linear_predict(w, b, records, k, lead, xn, yn):
    out = []
    for x, y in records:
        z = (np.asarray(x, np.float64) - xn[0]) / xn[1]
        n_fft = 1 << (z.size - 1).bit_length()
        a = np.fft.irfft(np.fft.rfft(z, n_fft) * np.fft.rfft(w, n_fft), n_fft)[k - 1 : z.size] + b
        off = k - 1 - lead
        out.append((a, (np.asarray(y, np.float64)[off : off + a.size] - yn[0]) / yn[1]))
    return out


def _score(pairs):
    return float(
        np.mean([1.0 - np.sum((t - p) ** 2) / np.sum((t - t.mean()) ** 2) for p, t in pairs])
    )


def least_squares_tdnn(
    records: Sequence[Record],
    config: TDNNConfig | int,
    *,
    val_records: Sequence[Record] | None = None,
    ridge: Sequence[float] = (1e-7, 1e-5, 1e-3),
    linear_range: float = 0.01,
    key: jax.Array | None = None,
    **hyperparameters,
) -> tuple[TDNN, float, float]:
    """TDNN whose first unit is the ridge least-squares FIR; returns (model, ridge, val R2).

    `config`: a `estimators.TDNNConfig` or the number of delays K, with `hyperparameters`
    (fields of `TDNNConfig`: `hidden`, `lead`, `rate_hz`, ...) replacing its values.

    The FIR maps the normalised speed to the normalised pressure; with `tanh` it enters in the
    linear range (pre-activation std `linear_range`, 0.01: at a 6-sigma peak tanh(0.06) is 0.12 %
    short of 0.06) and the output weight undoes that scale, so the model starts at the linear
    optimum. (At std 0.1 the peaks reach tanh(0.6) = 0.9 x 0.6: the net cut every Pmax by ~10 %
    and lost 0.003-0.03 in R2 against its own least-squares FIR.) Extra units start small.
    """
    cfg = tdnn_config(config, **hyperparameters)
    n_delays, lead, activation = cfg.n_delays, cfg.lead, cfg.activation
    key = jax.random.key(0) if key is None else key
    check_records(records, n_delays, "records")
    feature = FEATURES[cfg.feature]
    records = [(np.asarray(feature(np.asarray(x, np.float64))), y) for x, y in records]
    val_records = (
        None
        if val_records is None
        else [(np.asarray(feature(np.asarray(x, np.float64))), y) for x, y in val_records]
    )
    xs = np.concatenate([np.asarray(x, np.float64) for x, _ in records])
    ys = np.concatenate([np.asarray(y, np.float64) for _, y in records])
    xn, yn = (xs.mean(), xs.std() or 1.0), (ys.mean(), ys.std() or 1.0)
    g, c, mu, ubar = _normal_equations(records, n_delays, lead, xn, yn)
    val = records if val_records is None else val_records
    scale = np.trace(g) / n_delays
    best = None
    for lam in ridge:
        reg = g + lam * scale * np.eye(n_delays)
        try:
            w = scipy.linalg.cho_solve(scipy.linalg.cho_factor(reg, check_finite=False), c)
        except np.linalg.LinAlgError:
            continue
        b = float(ubar - mu @ w)
        score = _score(_linear_predict(w, b, val, n_delays, lead, xn, yn))
        if best is None or score > best[0]:
            best = (score, lam, w, b)
    if best is None:
        raise ValueError("least squares failed for every ridge value: the speed is constant?")
    score, lam, w, b = best
    pairs = _linear_predict(w, b, records, n_delays, lead, xn, yn)
    dtype = jnp.result_type(float)
    model = TDNN(
        cfg,
        x_norm=Normaliser(jnp.asarray(xn[0], dtype), jnp.asarray(xn[1], dtype)),
        y_norm=Normaliser(jnp.asarray(yn[0], dtype), jnp.asarray(yn[1], dtype)),
        key=key,
    )
    a_std = float(np.std(np.concatenate([p for p, _ in pairs]))) or 1.0
    s = 1.0 if activation == "identity" else linear_range / a_std
    if activation in ("identity", "tanh"):
        out0, bias0 = 1.0 / s, 0.0
    else:
        # Other activations: linearise around 0 (value g0, slope g1).
        g = {"softplus": (np.log(2.0), 0.5), "sigmoid": (0.5, 0.25)}[activation]
        out0, bias0 = 1.0 / (s * g[1]), -g[0] / (s * g[1])
    weight = model.weight.at[0].set(jnp.asarray(w * s, dtype))
    out_w = (0.01 * model.out_weight).at[0].set(out0)
    model = eqx.tree_at(
        lambda m: (m.weight, m.out_weight, m.out_bias),
        model,
        (weight, jnp.asarray(out_w, dtype), jnp.asarray(b + bias0, dtype)),
    )
    return model, float(lam), score


def check_records(records, n_delays, name):
    if not records:
        raise ValueError(f"{name} is empty: give at least one (speed, pressure) record.")
    for i, (x, y) in enumerate(records):
        if np.shape(x) != np.shape(y) or np.ndim(x) != 1:
            raise ValueError(
                f"{name}[{i}]: speed {np.shape(x)} and pressure {np.shape(y)} must be 1-D and "
                "of one length (aligned on one time grid)."
            )
        if np.shape(x)[0] < n_delays + 1:
            raise ValueError(
                f"{name}[{i}] has {np.shape(x)[0]} samples, shorter than the delay window "
                f"K = {n_delays}: give longer records or a smaller n_delays."
            )


def windows(records: Sequence[Record], n_delays: int, lead: int, out_len: int):
    """Overlapping training windows: {"x": [B, K - 1 + S], "y": [B, S]} (S = `out_len`)."""
    xs, ys = [], []
    off = n_delays - 1 - lead
    for x, y in records:
        x, y = np.asarray(x), np.asarray(y)
        n_out = x.size - n_delays + 1
        s = min(out_len, n_out)
        for start in range(0, n_out - s + 1, s):
            xs.append(x[start : start + n_delays - 1 + s])
            ys.append(y[start + off : start + off + s])
    lens = {len(v) for v in xs}
    if len(lens) > 1:  # records shorter than out_len: cut every window to the shortest
        m = min(lens)
        xs = [v[:m] for v in xs]
        ys = [v[: m - n_delays + 1] for v in ys]
    dtype = jnp.result_type(float)
    return {"x": jnp.asarray(np.stack(xs), dtype), "y": jnp.asarray(np.stack(ys), dtype)}


def tdnn_loss(model: TDNN, batch) -> jax.Array:
    """Mean squared error in normalised pressure units over a batch of windows."""
    pred = jax.vmap(model)(batch["x"])
    return jnp.mean((model.y_norm.forward(pred) - model.y_norm.forward(batch["y"])) ** 2)


def peak_weighted_loss(peak_weight: float):
    """Weighted MSE, w = 1 + peak_weight * max(u, 0)^2 with u the normalised true pressure: the
    samples near the peaks count more, which undoes the least-squares shrinkage of the peak
    (Pmax) at some cost in R2."""

    def loss(model: TDNN, batch) -> jax.Array:
        u = model.y_norm.forward(batch["y"])
        w = 1.0 + peak_weight * jax.nn.relu(u) ** 2
        err = model.y_norm.forward(jax.vmap(model)(batch["x"])) - u
        return jnp.mean(w * err**2) / jnp.mean(w)

    return loss


def fit_tdnn(
    records: Sequence[Record],
    config: TDNNConfig | int = 1000,
    *,
    val_records: Sequence[Record] | None = None,
    steps: int = 300,
    learning_rate: float = 1e-4,
    batch_size: int | None = 16,
    window: int = 2048,
    ridge: Sequence[float] = (1e-7, 1e-5, 1e-3),
    peak_weight: float = 0.0,
    key: jax.Array | None = None,
    progress: bool = False,
    **hyperparameters,
) -> tuple[TDNN, TDNNFit]:
    """Fit a TDNN to aligned (speed rad/s, pressure Pa) records at `rate_hz`.

    `config`: a `estimators.TDNNConfig` or the number of delays K (default 1000), with
    `hyperparameters` (fields of `TDNNConfig`: `hidden`, `lead`, `rate_hz`, ...) replacing its
    values.

    Least squares first (`least_squares_tdnn`), then `steps` Adam steps of `fit.train` on
    windows of `window` outputs, validation R2 deciding which model comes back. `steps=0`
    returns the least-squares model. `peak_weight > 0` trains on `peak_weighted_loss` instead
    of the MSE and returns the trained model (best on the weighted validation loss).
    `cycle_alpha` records the conditioning the speed records went through
    (`estimators.speed_signal(cycle_alpha=)`), so that predicting repeats it.

    !!! example
        ```python
        import numpy as np
        from fit import fit_tdnn
        t = np.arange(20000) / 10240.0
        x = 300 + np.sin(2 * np.pi * 25 * t)
        y = 1e5 * (2 + np.cos(2 * np.pi * 25 * t - 0.3))
        model, info = fit_tdnn([(x[:16000], y[:16000])], 600, val_records=[(x[16000:], y[16000:])],
                               steps=50)
        info.val_r2
        ```
    """
    c = tdnn_config(config, **hyperparameters)
    key = jax.random.key(0) if key is None else key
    k_init, k_train = jax.random.split(key)
    val = records if val_records is None else val_records
    check_records(val, c.n_delays, "val_records")
    model, lam, score_ls = least_squares_tdnn(records, c, val_records=val, ridge=ridge, key=k_init)
    if steps <= 0:
        return model, TDNNFit(lam, score_ls, score_ls, None, "least_squares")
    loss = tdnn_loss if peak_weight <= 0 else peak_weighted_loss(peak_weight)
    trained, report, score = adam_refine(
        model,
        loss,
        records,
        val,
        window=window,
        steps=steps,
        batch_size=batch_size,
        learning_rate=learning_rate,
        key=k_train,
        progress=progress,
        description=f"TDNN K={c.n_delays}",
    )
    if score >= score_ls or peak_weight > 0:
        return trained, TDNNFit(lam, score_ls, score, report, "trained")
    return model, TDNNFit(lam, score_ls, score_ls, report, "least_squares")


def adam_refine(
    model: TDNN,
    loss,
    records: Sequence[Record],
    val_records: Sequence[Record],
    *,
    window: int,
    steps: int,
    batch_size: int | None,
    learning_rate: float,
    key,
    progress: bool,
    description: str,
) -> tuple[TDNN, TrainReport, float]:
    """Adam on `loss` over the records' windows from `model`, stopped early on the validation
    records' loss (every 25 steps, patience 8): (trained model, report, validation R2).

    !!! example
        ```python
        import jax, numpy as np
        from estimators import TDNN, tdnn_config
        from fit.tdnn.least_squares import adam_refine, tdnn_loss
        x = np.sin(np.linspace(0, 40, 400)); rec = [(x, np.roll(x, 3))]
        m = TDNN(tdnn_config(8, hidden=4), key=jax.random.key(0))
        m, report, r2 = adam_refine(m, tdnn_loss, rec, rec, window=64, steps=20,
                                    batch_size=None, learning_rate=1e-3,
                                    key=jax.random.key(1), progress=False, description="demo")
        ```
    """
    data = windows(records, model.n_delays, model.lead, window)
    val_data = windows(val_records, model.n_delays, model.lead, window)
    bs = None if batch_size is None else min(batch_size, data["x"].shape[0])
    trained, report = train(
        model,
        loss,
        data,
        optimizer=optax.adam(learning_rate),
        steps=steps,
        batch_size=bs,
        val_data=val_data,
        val_every=max(1, min(25, steps)),
        patience=8,
        key=key,
        progress=progress,
        description=description,
    )
    return trained, report, evaluate_r2(trained, val_records)


def evaluate_r2(model: TDNN, records: Sequence[Record]) -> float:
    """Mean R2 of the model's prediction over records (valid part of each)."""
    scores = []
    for x, y in records:
        p = model(jnp.asarray(x))
        t = jnp.asarray(y)[model.offset : model.offset + p.shape[0]]
        scores.append(float(r2(t, p)))
    return float(np.mean(scores))
