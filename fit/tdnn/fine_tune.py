"""Fine-tuning a pretrained TDNN on a few real records (sim-to-real regime (c), issue 15).

The pretrained network (from twin data, `fit.tdnn.twin_data`) is the prior: its linearised FIR
w0 (the sum over units of output weight x FIR; tanh and identity are linear at the small
pre-activations `least_squares_tdnn` starts them at) is what the real records pull away from,
by ridge least squares towards it,

    min_w |u - Z w - b|^2 + lam tr(G)/K |w - w0|^2,

which is ridge least squares (`least_squares_tdnn`) of the pretrained model's residual, the
correction added to w0; lam is chosen on the validation records from `ridge` (large: the
twin's model; small: the real records' own least squares), and the pretrained model comes
back unchanged when no lam beats it there. `steps` Adam steps of `fit.train` on the real
windows follow, kept only when they raise the validation R2.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from estimators import TDNN
from fit.tdnn.least_squares import (
    TDNNFit,
    adam_refine,
    check_records,
    evaluate_r2,
    least_squares_tdnn,
    tdnn_loss,
)


def _linear(model: TDNN):
    """(W [K], B): the model as y = ym + ys (B + W * (x - xm) / xs) at small pre-activations."""
    if model.activation not in ("tanh", "identity"):
        raise ValueError(
            f"fine_tune_tdnn: a {model.activation} network has no linear prior; pretrain a "
            "tanh or identity TDNN."
        )
    o = np.asarray(model.out_weight, np.float64)
    w = o @ np.asarray(model.weight, np.float64)
    return w, float(o @ np.asarray(model.bias, np.float64) + float(model.out_bias))


def _residual(model: TDNN, records):
    """(x, y - the model's prediction) records; the first K - 1 - lead samples, which no window
    fits, hold the residual's mean."""
    out = []
    for x, y in records:
        r = np.asarray(y, np.float64)[model.offset :][: len(x) - model.n_delays + 1]
        r = r - np.asarray(model(jnp.asarray(x)), np.float64)
        full = np.full(len(x), float(np.mean(r)))
        full[model.offset : model.offset + r.size] = r
        out.append((np.asarray(x, np.float64), full))
    return out


def _norm(model):
    return (
        float(model.x_norm.mean),
        float(model.x_norm.std),
        float(model.y_norm.mean),
        float(model.y_norm.std),
    )


def _combined(model: TDNN, corr: TDNN, records, linear_range: float) -> TDNN:
    """One network equal to `model` + `corr` (both linear), in `model`'s normalisation."""
    xm1, xs1, ym1, ys1 = _norm(model)
    xm2, xs2, ym2, ys2 = _norm(corr)
    w1, b1 = _linear(model)
    w2, b2 = _linear(corr)
    w = w1 + w2 * (ys2 / ys1) * (xs1 / xs2)
    b = b1 + (ym2 + ys2 * (b2 + np.sum(w2) * (xm1 - xm2) / xs2)) / ys1
    a = [
        (np.asarray(model(jnp.asarray(x))) + np.asarray(corr(jnp.asarray(x))) - ym1) / ys1 - b
        for x, _ in records
    ]
    s = (
        1.0
        if model.activation == "identity"
        else linear_range / (float(np.std(np.concatenate(a))) or 1.0)
    )
    dtype = model.weight.dtype
    return eqx.tree_at(
        lambda m: (m.weight, m.bias, m.out_weight, m.out_bias),
        model,
        (
            model.weight.at[0].set(jnp.asarray(w * s, dtype)),
            jnp.zeros_like(model.bias),
            jnp.zeros_like(model.out_weight).at[0].set(1.0 / s),
            jnp.asarray(b, dtype),
        ),
    )


def fine_tune_tdnn(
    model: TDNN,
    records: Sequence,
    *,
    val_records: Sequence,
    ridge: Sequence[float] = (1e-5, 1e-3, 1e-1, 10.0),
    steps: int = 300,
    learning_rate: float = 1e-4,
    batch_size: int | None = 16,
    window: int = 2048,
    linear_range: float = 0.01,
    key: jax.Array | None = None,
) -> tuple[TDNN, TDNNFit]:
    """Fine-tune a pretrained TDNN on real (speed rad/s, pressure Pa) records at its rate.

    Returns the model and a `fit.TDNNFit` (`ridge`: the lam chosen, `kept`: "pretrained" when
    no lam beats the pretrained model on validation, else "least_squares" or "trained").

    !!! example
        ```python
        import jax, numpy as np
        from fit import fit_tdnn
        from fit.tdnn.fine_tune import fine_tune_tdnn
        t = np.arange(12000) / 10240.0
        x = 300 + np.sin(2 * np.pi * 25 * t)
        y = 1e5 * (2 + np.cos(2 * np.pi * 25 * t - 0.3))
        twin, _ = fit_tdnn([(x, 0.8 * y)], 400, steps=0)         # pretrained: 20 % off
        model, info = fine_tune_tdnn(twin, [(x[:8000], y[:8000])],
                                     val_records=[(x[8000:], y[8000:])], steps=0)
        info.kept, round(info.val_r2, 3)
        ```
    """
    k = model.n_delays
    check_records(records, k, "records")
    check_records(val_records, k, "val_records")
    _linear(model)  # a network with a linear prior
    score0 = evaluate_r2(model, val_records)
    corr, lam, _ = least_squares_tdnn(
        _residual(model, records),
        model.config,
        val_records=_residual(model, val_records),
        ridge=ridge,
        activation="identity",
        cycle_alpha=1.0,
    )
    tuned = _combined(model, corr, records, linear_range)
    score_ls = evaluate_r2(tuned, val_records)
    kept = "least_squares"
    if not score_ls > score0:
        tuned, lam, score_ls, kept = model, float("inf"), score0, "pretrained"
    if steps <= 0:
        return tuned, TDNNFit(lam, score_ls, score_ls, None, kept)
    trained, report, score = adam_refine(
        tuned,
        tdnn_loss,
        records,
        val_records,
        window=window,
        steps=steps,
        batch_size=batch_size,
        learning_rate=learning_rate,
        key=jax.random.key(0) if key is None else key,
        progress=False,
        description=f"TDNN fine-tune K={k}",
    )
    if score > score_ls:
        return trained, TDNNFit(lam, score_ls, score, report, "trained")
    return tuned, TDNNFit(lam, score_ls, score_ls, report, kept)
