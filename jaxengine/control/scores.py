"""How well a closed loop held MFB50, what it cost in spark activity, what it gave in efficiency."""

import numpy as np


def trailing_mean(values, n: int = 14):
    """Trailing n-cycle mean along axis 0 of [C, ...] (the first n-1 cycles average what there
    is), NaNs skipped: the MFB50 a 14-cycle-averaging calibration engineer reads."""
    x = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(x)
    s = np.concatenate([np.zeros_like(x[:1]), np.cumsum(np.where(ok, x, 0.0), axis=0)])
    c = np.concatenate([np.zeros_like(x[:1]), np.cumsum(ok, axis=0)]).astype(np.float64)
    k = np.arange(1, x.shape[0] + 1)
    lo = np.maximum(k - n, 0)
    cnt = c[k] - c[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, (s[k] - s[lo]) / np.maximum(cnt, 1), np.nan)


def loop_scores(result, *, settle_from: int = 0, average_cycles: int = 14) -> dict:
    """Scores of a `ClosedLoopResult` over cycles `settle_from` onwards, per cylinder pooled.

    - `mfb50_rms_deg`: RMS of true MFB50 - target per cycle (cycle-to-cycle variation included);
    - `mfb50_mean_rms_deg`: RMS of the trailing `average_cycles` mean of MFB50 - target (what
      the loop can hold: no controller can cancel a cycle's own random burn);
    - `mfb50_bias_deg`: mean error; `spark_activity_deg`: RMS cycle-to-cycle spark change;
    - `efficiency`: mean indicated efficiency; `estimate_rms_deg`: RMS estimate - true MFB50;
    - `valid_share`: share of cycles with a valid estimate.

    !!! example
        ```python
        import jax, jax.numpy as jnp, jaxengine as je
        spec = je.presets.get("si-1cyl")
        smap = je.control.SparkMap(jnp.array([2000.0]), jnp.array([0.6]), jnp.array([[20.0]]))
        loop = je.simulate_closed_loop(spec, je.OperatingPoint(intake_pressure_bar=0.6),
                                       je.control.MFB50PI(smap), n_cycles=4,
                                       key=jax.random.key(0))
        je.control.loop_scores(loop)["mfb50_rms_deg"]
        ```
    """
    s = slice(int(settle_from), None)
    true = np.asarray(result.mfb50_true, dtype=np.float64)
    target = np.asarray(result.mfb50_target, dtype=np.float64)
    err = (true - target)[s]
    mean_err = (trailing_mean(true, average_cycles) - target)[s]
    spark = np.asarray(result.spark_advance_deg, dtype=np.float64)
    dspark = np.diff(spark, axis=0)[max(int(settle_from) - 1, 0) :]
    est = np.asarray(result.mfb50_est, dtype=np.float64)
    rms = lambda x: float(np.sqrt(np.nanmean(np.square(x))))
    return {
        "mfb50_rms_deg": rms(err),
        "mfb50_mean_rms_deg": rms(mean_err),
        "mfb50_bias_deg": float(np.nanmean(err)),
        "spark_activity_deg": rms(dspark),
        "efficiency": float(np.nanmean(np.asarray(result.indicated_efficiency)[s])),
        "estimate_rms_deg": rms((est - true)[s]),
        "valid_share": float(np.mean(np.asarray(result.estimate_valid)[s])),
    }
