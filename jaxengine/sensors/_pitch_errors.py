"""Learning the tooth-pitch (machining) errors of a trigger wheel from recorded edge times."""

import equinox as eqx
import numpy as np

from ._decode import WheelDecoding, decode_wheel


class PitchErrors(eqx.Module):
    """Learned per-tooth edge errors of a trigger wheel (numpy).

    **Fields:**
    - `error_deg`: [n_teeth] edge angle error of each tooth (deg, positive = late), mean zero.
    - `residual_deg`: rms of the fit residual (deg): timer quantisation, jitter, unmodelled motion.
    - `n_revolutions`: revolutions used.
    """

    error_deg: np.ndarray = eqx.field(converter=lambda x: np.asarray(x, dtype=np.float64))
    residual_deg: np.ndarray = eqx.field(converter=lambda x: np.asarray(x, dtype=np.float64))
    n_revolutions: int = eqx.field(static=True)


def learn_pitch_errors(
    edge_times_s,
    pattern="60-2",
    *,
    ripple_orders=(),
    block_revolutions: int = 2,
    poly_degree: int = 3,
) -> PitchErrors:
    """Learn each tooth's edge error from a record of edge times (paper 002's speed correction).

    Within blocks of `block_revolutions` revolutions the sensor mass is assumed to move smoothly:
    Phi_j + eps_k(j) = sum_d c_d tau_j^d + sum_o a_o cos(o Phi_j) + b_o sin(o Phi_j), with Phi_j the
    nominal unwrapped angle of edge j, tau its normalised time, and a polynomial trend and
    engine-order ripple free per block. The tooth errors eps are shared by all blocks and found by
    least squares (block unknowns eliminated, Schur complement), mean zero.

    Learn on data where the motion is smooth between teeth: a coast-down or fuel cut-off, or give
    the engine orders of the speed ripple in `ripple_orders` (4-stroke: multiples of 0.5). A tooth
    error pattern at an integer order listed there cannot be told from a ripple that repeats every
    revolution, and comes back as zero. Fired data varies from cycle to cycle: keep blocks of one
    cycle (`block_revolutions=2`, the default) and give the orders up to where the ripple ends
    (a single cylinder at full load: 0.5 ... 12).

    **Arguments:**
    - `edge_times_s`: edge times of one record (s, float64), or a `WheelDecoding`.
    - `pattern`: the wheel's pattern spec.
    - `ripple_orders`: engine orders of the speed ripple to fit per block (e.g. `(0.5, 1, 1.5, 2)`).
    - `block_revolutions`, `poly_degree`: block length and trend polynomial degree.

    **Returns:** [`jaxengine.sensors.PitchErrors`][]; pass it to `decode_wheel(...,
    pitch_error_deg=...)` to correct the speed.

    !!! example
        ```python
        import numpy as np, jaxengine as je
        from jaxengine.sensors import synthetic_result
        res = synthetic_result(speed_rpm=3000.0, n_cycles=20)
        eps = np.random.default_rng(0).normal(0.0, 0.1, 58); eps -= eps.mean()
        tt = je.sensors.toothed_wheel(res, je.sensors.ToothedWheel("60-2", pitch_error_deg=eps))
        learned = je.sensors.learn_pitch_errors(tt.tooth_time, "60-2")
        np.abs(learned.error_deg - eps).max()          # ~0.01 deg (1 MHz timer)
        ```
    """
    dec = (
        edge_times_s
        if isinstance(edge_times_s, WheelDecoding)
        else decode_wheel(edge_times_s, pattern)
    )
    pat = dec.pattern
    n = pat.n_teeth
    if block_revolutions < 1:
        raise ValueError(f"block_revolutions must be >= 1, got {block_revolutions}.")
    orders = np.asarray(ripple_orders, dtype=np.float64).reshape(-1)
    known = dec.tooth_index >= 0
    t = dec.time_s[known]
    k = dec.tooth_index[known]
    # Nominal unwrapped angle (whether or not the decoding already applied pitch errors).
    phi = 360.0 * dec.revolution[known] + pat.tooth_angle_deg[k]
    rev = dec.revolution[known]
    block = (rev - rev.min()) // block_revolutions
    n_blocks = int(block.max()) + 1 if block.size else 0
    n_cols = poly_degree + 1 + 2 * orders.size

    normal = np.zeros((n, n))
    rhs = np.zeros(n)
    used_revs, resid_ss, resid_n, blocks_used = 0, 0.0, 0, []
    for b in range(n_blocks):
        sel = block == b
        if sel.sum() < n_cols + n // 2:
            continue
        tb, pb, kb = t[sel], phi[sel], k[sel]
        tau = (tb - tb[0]) / max(tb[-1] - tb[0], 1e-12) * 2.0 - 1.0
        cols = [tau**d for d in range(poly_degree + 1)]
        ang = np.deg2rad(pb)
        for o in orders:
            cols += [np.cos(o * ang), np.sin(o * ang)]
        a_mat = np.stack(cols, axis=1)
        q, _ = np.linalg.qr(a_mat)
        # Minimise |Q_perp (phi + E eps)|^2 over eps: E^T Q_perp E eps = -E^T Q_perp phi.
        e_q = np.zeros((n, q.shape[1]))
        np.add.at(e_q, kb, q)
        counts = np.bincount(kb, minlength=n).astype(np.float64)
        normal += np.diag(counts) - e_q @ e_q.T
        proj_phi = pb - q @ (q.T @ pb)
        rhs -= np.bincount(kb, weights=proj_phi, minlength=n)
        blocks_used.append((kb, q, pb))
        used_revs += len(np.unique(rev[sel]))
    if not blocks_used:
        raise ValueError(
            "edge_times_s: no block of decoded revolutions is long enough to learn pitch errors; "
            f"record at least {block_revolutions} revolutions."
        )
    # The constant (and any order listed in ripple_orders) is in the null space: the minimum-norm
    # solution sets those components to zero, hence a mean-zero result.
    eps = np.linalg.lstsq(normal, rhs, rcond=1e-10)[0]
    eps -= eps.mean()
    for kb, q, pb in blocks_used:
        r = pb + eps[kb]
        r = r - q @ (q.T @ r)
        resid_ss += float(r @ r)
        resid_n += r.size
    return PitchErrors(
        error_deg=eps, residual_deg=np.sqrt(resid_ss / max(resid_n, 1)), n_revolutions=used_revs
    )
