"""Fine-tuning a pretrained TDNN on a few real records (sim-to-real regime (c), issue 15).

The pretrained network (from twin data, `fit.tdnn.twin_data`) is the prior: its linearised FIR
w0 (the sum over units of output weight x FIR; tanh and identity are linear at the small
pre-activations `least_squares_tdnn` starts them at) is what the real records pull away from,
by ridge least squares towards it,

    min_w |u - Z w - b|^2 + lam tr(G)/K |w - w0|^2,

in the pretrained model's normalisation; lam is chosen on the validation records from
`ridge` (large: the twin's model; small: the real records' own least squares). `steps` Adam
steps of `fit.train` on the real windows follow, kept only when they raise the validation R2.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import scipy.linalg

from estimators import TDNN
from estimators.tdnn.config import FEATURES
from fit.tdnn.least_squares import (
    TDNNFit,
    _linear_predict,
    _normal_equations,
    _score,
    check_records,
    evaluate_r2,
    tdnn_loss,
    windows,
)
from fit.training.loop import train


def _prior(model: TDNN):
    if model.activation not in ("tanh", "identity"):
        raise ValueError(
            f"fine_tune_tdnn: a {model.activation} network has no linear prior; pretrain a "
            "tanh or identity TDNN."
        )
    return np.asarray(model.out_weight, np.float64) @ np.asarray(model.weight, np.float64)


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
    k, lead = model.n_delays, model.lead
    check_records(records, k, "records")
    check_records(val_records, k, "val_records")
    feature = FEATURES[model.feature]
    prep = lambda rs: [(np.asarray(feature(np.asarray(x, np.float64))), y) for x, y in rs]
    recs, val = prep(records), prep(val_records)
    xn = (float(model.x_norm.mean), float(model.x_norm.std))
    yn = (float(model.y_norm.mean), float(model.y_norm.std))
    w0 = _prior(model)
    score0 = evaluate_r2(model, val_records)
    g, c, mu, ubar = _normal_equations(recs, k, lead, xn, yn)
    scale = np.trace(g) / k
    best = None
    for lam in ridge:
        reg = g + lam * scale * np.eye(k)
        try:
            w = scipy.linalg.cho_solve(
                scipy.linalg.cho_factor(reg, check_finite=False), c + lam * scale * w0
            )
        except np.linalg.LinAlgError:
            continue
        b = float(ubar - mu @ w)
        score = _score(_linear_predict(w, b, val, k, lead, xn, yn))
        if best is None or score > best[0]:
            best = (score, lam, w, b)
    if best is None or best[0] <= score0:
        tuned, lam, score_ls, kept = model, float("inf"), score0, "pretrained"
    else:
        score_ls, lam, w, b = best
        a = np.concatenate([p for p, _ in _linear_predict(w, b, recs, k, lead, xn, yn)])
        s = 1.0 if model.activation == "identity" else linear_range / (float(np.std(a)) or 1.0)
        dtype = model.weight.dtype
        out_w = (0.01 * model.out_weight).at[0].set(1.0 / s)
        tuned = eqx.tree_at(
            lambda m: (m.weight, m.bias, m.out_weight, m.out_bias),
            model,
            (
                model.weight.at[0].set(jnp.asarray(w * s, dtype)),
                jnp.zeros_like(model.bias),
                out_w,
                jnp.asarray(b, dtype),
            ),
        )
        kept = "least_squares"
    if steps <= 0:
        return tuned, TDNNFit(lam, score_ls, score_ls, None, kept)
    data = windows(records, k, lead, window)
    val_data = windows(val_records, k, lead, window)
    bs = None if batch_size is None else min(batch_size, data["x"].shape[0])
    trained, report = train(
        tuned,
        tdnn_loss,
        data,
        optimizer=optax.adam(learning_rate),
        steps=steps,
        batch_size=bs,
        val_data=val_data,
        val_every=max(1, min(25, steps)),
        patience=8,
        key=jax.random.key(0) if key is None else key,
        progress=False,
        description=f"TDNN fine-tune K={k}",
    )
    score = evaluate_r2(trained, val_records)
    if score > score_ls:
        return trained, TDNNFit(lam, score_ls, score, report, "trained")
    return tuned, TDNNFit(lam, score_ls, score_ls, report, kept)
