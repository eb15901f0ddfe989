"""LOLIMOT construction (Nelles' local linear model tree) and gradient fine-tuning.

Construction (paper 002; Nelles, Nonlinear System Identification, ch. 13): start with one local
linear model on the whole mapped input box [-1, 1]^p; repeatedly take the local model with the
largest local loss sum_n Phi_i(u_n) e_n^2, try halving its hyper-rectangle along every axis, refit
all local models by weighted least squares with the new validity functions (centre = rectangle
centre, sigma_ij = sigma_L * extent_ij), keep the split with the smallest global loss, until M
local models. Fine-tuning then moves centres, widths and local weights by gradient descent through
`fit.train` (beyond the paper).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from estimators import Lolimot
from fit.training.loop import TrainReport, train


__all__ = ["LolimotReport", "cycle_averaged", "lolimot", "fine_tune_lolimot"]


@dataclasses.dataclass(frozen=True)
class LolimotReport:
    """What the construction did.

    - `rmse`: [M] training RMSE after each step of the tree (1, 2, ..., M local models).
    - `splits`: [(model index, input index)] of each split, in order.
    - `rectangles`: [M, 2, p] the final hyper-rectangles (mapped units).
    - `fine_tune`: the `fit.TrainReport` of the fine-tuning, or None.
    - `rmse_fine_tuned`: training RMSE after fine-tuning (None without it).
    """

    rmse: np.ndarray
    splits: list
    rectangles: np.ndarray
    fine_tune: TrainReport | None = None
    rmse_fine_tuned: float | None = None


def _check_xy(x, y, name="x"):
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"fit.lolimot: {name} must be [n_samples, n_inputs], got shape {x.shape}")
    if y.shape != (x.shape[0],):
        raise ValueError(
            f"fit.lolimot: y must be [n_samples] = [{x.shape[0]}] to match {name}, got {y.shape}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError(
            "fit.lolimot: x and y must be finite; drop cycles with NaN features or labels "
            "(misfires) before fitting"
        )
    return x, y


def cycle_averaged(x, y, ok, n: int = 4):
    """Training samples from n-cycle trailing averages of inputs and labels within each
    operating point: `x` [ops, cycles, ..., p], `y` and `ok` (usable cycles) [ops, cycles, ...];
    returns (x [N, p], y [N]) of the windows with n usable cycles. n = 1: the usable cycles.

    Why: the per-cycle synthetic torque carries sensor noise, and a least-squares fit on noisy
    inputs shrinks its slopes toward the mean (errors in variables, regression dilution), which
    shows as a per-operating-point bias after the 14-cycle moving average. Averaging n cycles
    divides that noise variance by n while the label is averaged alike; the model is still
    applied to single cycles.

    !!! example
        ```python
        import numpy as np, fit
        rng = np.random.default_rng(0)
        x = rng.normal(size=(3, 50, 4, 15))               # [ops, cycles, cylinders, inputs]
        label = 10.0 + x[..., 6] + 0.3 * rng.normal(size=(3, 50, 4))  # MFB50 per cycle, deg
        ok = np.ones((3, 50, 4), bool)                    # the usable cycles
        xs, ys = fit.cycle_averaged(x, label, ok, 4)      # x [ops, 50, 4, 15] -> xs [N, 15]
        model, _ = fit.lolimot(xs, ys, n_models=5, sigma=0.5)
        ```
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = np.asarray(ok, dtype=bool)
    if x.shape[:-1] != y.shape or ok.shape != y.shape or x.ndim < 3:
        raise ValueError(
            f"fit.cycle_averaged: x [ops, cycles, ..., p] must match y and ok [ops, cycles, ...];"
            f" got {x.shape}, {y.shape}, {ok.shape}"
        )
    if int(n) < 1:
        raise ValueError(f"fit.cycle_averaged: n must be >= 1, got {n}")
    ok = ok & np.isfinite(y) & np.all(np.isfinite(x), axis=-1)
    n = int(n)
    if n == 1:
        return x[ok], y[ok]

    def trailing(a, w):
        c = np.cumsum(np.where(w, a, 0.0), axis=1)
        c = np.concatenate([np.zeros_like(c[:, :1]), c], axis=1)
        return c[:, n:] - c[:, :-n]

    cnt = trailing(ok.astype(np.float64), np.ones_like(ok))
    full = cnt == n
    xs = trailing(x, ok[..., None]) / n
    ys = trailing(y, ok) / n
    return xs[full], ys[full]


def _validities(u, rects, sigma):
    """Phi [N, M] of the rectangles [M, 2, p] (eq. 7, numerically stable)."""
    lo, hi = rects[:, 0], rects[:, 1]
    c = 0.5 * (lo + hi)
    s = sigma * (hi - lo)
    z = (u[:, None, :] - c[None]) / s[None]
    log_psi = -0.5 * np.sum(z * z, axis=-1)
    log_psi -= log_psi.max(axis=1, keepdims=True)
    psi = np.exp(log_psi)
    return psi / psi.sum(axis=1, keepdims=True)


def _wls(u, y, phi, ridge):
    """Local weighted least squares of every local model: w [M, p+1]."""
    n, p = u.shape
    X = np.concatenate([np.ones((n, 1)), u], axis=1)  # [N, p+1]
    # per-model Gram matrices through BLAS (~8x faster than a three-operand einsum)
    A = np.stack([(X * phi[:, m, None]).T @ X for m in range(phi.shape[1])])
    b = (phi * y[:, None]).T @ X
    scale = np.trace(A, axis1=1, axis2=2)[:, None, None] / (p + 1)
    A = A + ridge * scale * np.eye(p + 1)[None]
    return np.linalg.solve(A, b[..., None])[..., 0]


def _training_statistics(u, ridge=1e-6):
    """Mean [p], inverse Cholesky factor W [p, p] of the covariance (a relative ridge keeps it
    invertible for strongly correlated inputs) and the largest squared Mahalanobis distance
    |W (u - mean)|^2 of the mapped training inputs u [N, p]."""
    mean = u.mean(axis=0)
    cov = np.cov(u, rowvar=False).reshape(u.shape[1], u.shape[1])
    cov = cov + ridge * np.trace(cov) / u.shape[1] * np.eye(u.shape[1])
    whiten = np.linalg.inv(np.linalg.cholesky(cov))
    d2 = np.sum(((u - mean) @ whiten.T) ** 2, axis=1)
    return mean, whiten, float(d2.max())


def _evaluate(u, y, rects, sigma, ridge):
    phi = _validities(u, rects, sigma)
    w = _wls(u, y, phi, ridge)
    X = np.concatenate([np.ones((u.shape[0], 1)), u], axis=1)
    yhat = np.sum(phi * (X @ w.T), axis=1)
    e = y - yhat
    return w, phi, e


def lolimot(
    x,
    y,
    *,
    n_models: int = 5,
    sigma: float = 0.24,
    input_range=None,
    input_names: tuple[str, ...] = (),
    ridge: float = 1e-6,
    min_share: float = 0.0,
    region_inputs=None,
    dtype=jnp.float32,
) -> tuple[Lolimot, LolimotReport]:
    """Build a LOLIMOT model of `y` from inputs `x` by axis-orthogonal splits of the worst model.

    Args:
        x: [N, p] raw inputs (any units); mapped to [-1, 1] by `input_range` (default: the
            training min and max of each input).
        y: [N] outputs (MFB50 in deg for the combustion sensor).
        n_models: M, the number of local linear models.
        sigma: sigma_L; each width is sigma_L times the extent of its rectangle.
        input_range: optional (low [p], high [p]) of the raw inputs.
        ridge: relative Tikhonov term of each local least-squares problem.
        min_share: a split is only kept if both halves hold at least this share of the
            worst model's validity mass (0 = Nelles' plain rule).
        region_inputs: [N', p] raw inputs the out-of-region statistics are taken from (default
            `x`); the per-cycle inputs when `x` holds cycle averages, whose spread is smaller.

    Returns: (model, `LolimotReport`).

    !!! example
        ```python
        import numpy as np, fit
        x = np.random.default_rng(0).uniform(-1, 1, (500, 2))
        y = np.where(x[:, 0] > 0, 2 * x[:, 0], -x[:, 0]) + x[:, 1]
        model, report = fit.lolimot(x, y, n_models=4, sigma=0.2)
        report.rmse                      # training RMSE after 1..4 models
        ```
    """
    if int(n_models) < 1:
        raise ValueError(f"fit.lolimot: n_models must be >= 1, got {n_models}")
    if not float(sigma) > 0:
        raise ValueError(f"fit.lolimot: sigma (sigma_L) must be > 0, got {sigma}")
    x, y = _check_xy(x, y)
    p = x.shape[1]
    if input_names and len(input_names) != p:
        raise ValueError(f"fit.lolimot: {len(input_names)} input_names for {p} inputs")
    if input_range is None:
        low, high = x.min(axis=0), x.max(axis=0)
    else:
        low, high = (np.asarray(r, dtype=np.float64) for r in input_range)
    if np.any(high - low <= 0):
        bad = [int(j) for j in np.nonzero(high - low <= 0)[0]]
        raise ValueError(
            f"fit.lolimot: inputs {bad} are constant over the training data; drop them or pass "
            "input_range=(low, high)"
        )
    u = 2.0 * (x - low) / (high - low) - 1.0

    rects = np.array([[-np.ones(p), np.ones(p)]])
    w, phi, e = _evaluate(u, y, rects, sigma, ridge)
    rmse = [float(np.sqrt(np.mean(e**2)))]
    splits = []
    while len(rects) < int(n_models):
        local = np.sum(phi * e[:, None] ** 2, axis=0)
        order = np.argsort(-local)
        found = None
        for worst in order:  # the worst model; the next one if none of its splits is admissible
            best = None
            for j in range(p):
                lo, hi = rects[worst]
                mid = 0.5 * (lo[j] + hi[j])
                a_hi, b_lo = hi.copy(), lo.copy()
                a_hi[j] = mid
                b_lo[j] = mid
                cand = np.concatenate(
                    [np.delete(rects, worst, axis=0), [[lo, a_hi]], [[b_lo, hi]]], axis=0
                )
                if min_share > 0:
                    share = phi[:, worst] * (u[:, j] < mid)
                    frac = share.sum() / max(phi[:, worst].sum(), 1e-300)
                    if min(frac, 1 - frac) < min_share:
                        continue
                cw, cphi, ce = _evaluate(u, y, cand, sigma, ridge)
                loss = float(np.sum(ce**2))
                if best is None or loss < best[0]:
                    best = (loss, cand, cw, cphi, ce, (int(worst), j))
            if best is not None:
                found = best
                break
        if found is None:
            break
        _, rects, w, phi, e, split = found
        splits.append(split)
        rmse.append(float(np.sqrt(np.mean(e**2))))

    if region_inputs is None:
        u_region = u
    else:
        xr = np.asarray(region_inputs, np.float64)
        u_region = 2.0 * (xr - low) / (high - low) - 1.0
    mean, whiten, d2_max = _training_statistics(u_region)
    model = Lolimot(
        input_low=jnp.asarray(low, dtype),
        input_high=jnp.asarray(high, dtype),
        centres=jnp.asarray(0.5 * (rects[:, 0] + rects[:, 1]), dtype),
        widths=jnp.asarray(sigma * (rects[:, 1] - rects[:, 0]), dtype),
        weights=jnp.asarray(w, dtype),
        input_names=tuple(input_names),
        split_inputs=tuple(sorted({int(j) for _, j in splits})),
        train_mean=jnp.asarray(mean, dtype),
        train_whiten=jnp.asarray(whiten, dtype),
        train_d2_max=jnp.asarray(d2_max, dtype),
    )
    return model, LolimotReport(rmse=np.asarray(rmse), splits=splits, rectangles=rects)


class _Tuned(eqx.Module):
    centres: jax.Array
    widths: jax.Array
    weights: jax.Array


def fine_tune_lolimot(
    model: Lolimot,
    x,
    y,
    *,
    val=None,
    steps: int = 2000,
    learning_rate: float = 3e-3,
    patience: int | None = 10,
    val_every: int = 50,
    key=None,
    progress: bool = False,
    anchor: float = 0.0,
) -> tuple[Lolimot, TrainReport]:
    """Fine-tune centres, widths and local weights of a built model by Adam through `fit.train`
    (mean squared error over `x`, `y`); `val=(x_val, y_val)` keeps the best model on validation
    and stops early. The input mapping is held fixed. `anchor` > 0 adds
    anchor * mean(((c - c0) / s0)^2 + log(s / s0)^2 + ((w - w0) / sd(y))^2) to the loss (in units
    of var(y)): a pull back to the constructed model, so that the tuning refines rather than
    refits it.

    !!! example
        ```python
        import numpy as np, fit
        x = np.random.default_rng(0).uniform(-1, 1, (500, 2))
        y = np.where(x[:, 0] > 0, 2 * x[:, 0], -x[:, 0]) + x[:, 1]
        model, _ = fit.lolimot(x[:400], y[:400], n_models=4, sigma=0.2)
        x_val, y_val = x[400:], y[400:]
        tuned, report = fit.fine_tune_lolimot(model, x[:400], y[:400], val=(x_val, y_val),
                                              steps=200)
        ```
    """
    x, y = _check_xy(x, y)
    dtype = model.centres.dtype
    scale = float(np.var(y)) or 1.0
    data = {"x": jnp.asarray(x, dtype), "y": jnp.asarray(y, dtype)}
    val_data = None
    if val is not None:
        xv, yv = _check_xy(*val, name="val x")
        val_data = {"x": jnp.asarray(xv, dtype), "y": jnp.asarray(yv, dtype)}

    def rebuild(t: _Tuned) -> Lolimot:
        return eqx.tree_at(
            lambda m: (m.centres, m.widths, m.weights), model, (t.centres, t.widths, t.weights)
        )

    c0, s0, w0 = model.centres, model.widths, model.weights
    y_sd = float(np.sqrt(scale))

    def loss(t, batch):
        fit_term = jnp.mean((rebuild(t)._predict(batch["x"]) - batch["y"]) ** 2) / scale
        if not anchor:
            return fit_term
        pull = (
            jnp.mean(((t.centres - c0) / s0) ** 2)
            + jnp.mean(jnp.log(t.widths / s0) ** 2)
            + jnp.mean(((t.weights - w0) / y_sd) ** 2)
        )
        return fit_term + anchor * pull

    start = _Tuned(model.centres, model.widths, model.weights)
    tuned, report = train(
        start,
        loss,
        data,
        optimizer=optax.adam(learning_rate),
        steps=steps,
        val_data=val_data,
        val_every=val_every,
        patience=patience,
        key=key,
        progress=progress,
        description="LOLIMOT fine-tuning",
    )
    return rebuild(tuned), report
