"""Decoding a trigger wheel from its edge times alone, as an ECU does (numpy, any length)."""

import warnings

import equinox as eqx
import numpy as np

from ._pattern import WheelPattern, wheel_pattern


# Each interval is judged against the median of its 2*_HALF_WINDOW neighbours (itself left out): a
# local speed reference that a gap, the long teeth after it and a +-15 % in-cycle ripple barely
# move.
_HALF_WINDOW = 3
# A tooth alignment is accepted if, over one revolution either side of an edge, it explains every
# gap / no-gap decision but this many, and the next best alignment does worse by at least 2.
_TOLERATED_MISMATCHES = 1
_CHUNK = 20000


def _f64(x):
    return np.asarray(x, dtype=np.float64)


class WheelDecoding(eqx.Module):
    """A decoded trigger wheel (numpy arrays: float64 times survive without x64).

    **Fields** (one entry per edge unless said otherwise):
    - `time_s`: the edge times that were decoded (s, float64).
    - `tooth_index`: tooth number, 0 = first tooth after the (reference) gap; -1 where unknown.
    - `gap_index`: indices of the edges that follow a gap (first tooth after each gap), [n_gaps].
    - `speed`: raw per-tooth speed, paper 001 eq. 11: tooth angle since the previous edge / elapsed
      time (rad/s); NaN where either edge is unknown. Pitch errors, when given, are corrected.
    - `angle_deg`: wheel angle of the edge unwrapped over the record (deg; revolutions counted at
      tooth 0, the first known revolution is 0); NaN where unknown.
    - `revolution`: revolution counter per edge (-1 where unknown).
    """

    time_s: np.ndarray = eqx.field(converter=_f64)
    tooth_index: np.ndarray = eqx.field(converter=np.asarray)
    gap_index: np.ndarray = eqx.field(converter=np.asarray)
    speed: np.ndarray = eqx.field(converter=_f64)
    angle_deg: np.ndarray = eqx.field(converter=_f64)
    revolution: np.ndarray = eqx.field(converter=np.asarray)
    pattern: WheelPattern = eqx.field(static=True)


def check_edge_times(edge_times_s, pattern: WheelPattern, name: str = "edge_times_s") -> np.ndarray:
    given = np.asarray(edge_times_s)
    t = given.astype(np.float64)
    if given.dtype == np.float32 and t.size and np.max(np.abs(t)) > 1.0:
        warnings.warn(
            f"{name} is float32: beyond 1 s it resolves edges to ~{np.max(np.abs(t)) * 6e-8:.1e} s "
            "only; pass float64 times (ToothTimes.tooth_time is float64).",
            stacklevel=3,
        )
    if t.ndim != 1:
        raise ValueError(f"{name} must be 1-D (one record of edge times), got shape {t.shape}.")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{name} holds NaN or inf: drop those edges before decoding.")
    need = pattern.n_teeth + 2
    if t.size < need:
        raise ValueError(
            f"{name} has {t.size} edges; decoding pattern {pattern.name or pattern.n_positions!r} "
            f"needs at least {need} (one revolution and its gap): record longer."
        )
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        raise ValueError(
            f"{name} is not strictly increasing (first at edge {bad[0] + 1}: "
            f"{t[bad[0]]!r} then {t[bad[0] + 1]!r}): sort the edges and remove duplicates."
        )
    return t


def _normalised_intervals(t: np.ndarray) -> np.ndarray:
    """r_i = (t_i - t_{i-1}) / median of neighbouring intervals; NaN for edge 0."""
    dt = np.diff(t)
    n = dt.size
    w = _HALF_WINDOW
    padded = np.concatenate([np.full(w, np.nan), dt, np.full(w, np.nan)])
    shifts = [padded[w + s : w + s + n] for s in range(-w, w + 1) if s != 0]
    ref = np.nanmedian(np.stack(shifts), axis=0)
    return np.concatenate([[np.nan], dt / ref])


def _classify(r: np.ndarray, pattern: WheelPattern) -> np.ndarray:
    """Missing positions read from each normalised interval (nearest of the pattern's gap sizes)."""
    sizes = np.unique(np.concatenate([[0], pattern.gap_before]))
    cls = sizes[np.argmin(np.abs(np.nan_to_num(r, nan=1.0)[:, None] - (1.0 + sizes)[None, :]), 1)]
    cls = cls.astype(np.int64)
    cls[~np.isfinite(r)] = -1  # unknown: matches anything
    return cls


def _align(cls: np.ndarray, pattern: WheelPattern) -> np.ndarray:
    """Tooth index per edge from the gap decisions: the alignment that best explains a window of
    one revolution either side; -1 where no alignment is clearly best."""
    n = pattern.n_teeth
    expect = pattern.gap_before
    n_e = cls.size
    out = np.full(n_e, -1, dtype=np.int64)
    p = np.arange(n)[:, None]
    for s0 in range(0, n_e, _CHUNK):
        lo, hi = max(0, s0 - n), min(n_e, s0 + _CHUNK + n)
        i = np.arange(lo, hi)[None, :]
        c = cls[lo:hi][None, :]
        mism = ((c >= 0) & (c != expect[(i + p) % n])).astype(np.int32)
        cs = np.concatenate([np.zeros((n, 1), np.int32), np.cumsum(mism, axis=1)], axis=1)
        centre = np.arange(s0, min(s0 + _CHUNK, n_e))
        a = np.clip(centre - n, lo, hi) - lo
        b = np.clip(centre + n + 1, lo, hi) - lo
        cost = cs[:, b] - cs[:, a]  # [alignments, edges]
        order = np.argsort(cost, axis=0, kind="stable")
        best = np.take_along_axis(cost, order[:1], 0)[0]
        second = np.take_along_axis(cost, order[1:2], 0)[0] if n > 1 else best + 99
        ok = (best <= _TOLERATED_MISMATCHES) & (second - best >= 2)
        out[centre] = np.where(ok, (centre + order[0]) % n, -1)
    return out


def _ambiguous(pattern: WheelPattern) -> bool:
    """True if some rotation of the gap sequence reproduces it (the gaps cannot be told apart)."""
    g = pattern.gap_before
    return any(np.array_equal(np.roll(g, s), g) for s in range(1, pattern.n_teeth))


def decode_wheel(edge_times_s, pattern="60-2", *, pitch_error_deg=None) -> WheelDecoding:
    """Find the gap and number the teeth of a trigger wheel from its edge times alone.

    Each interval is divided by the median of its neighbours, read as a gap of M missing teeth when
    nearest to M + 1, and the tooth numbering is the alignment of the pattern that explains those
    readings over a revolution either side (one misreading tolerated). This holds through the
    speed ripple of a single cylinder at full load (+-15 % in a cycle) and long first teeth after
    the gap, and drops to -1 around lost or extra edges, resynchronising at the next gap.

    **Arguments:**
    - `edge_times_s`: 1-D edge times of one record (s; numpy float64 recommended), strictly
      increasing; one edge per tooth.
    - `pattern`: pattern spec (`"60-2"`, `"36-1"`, `"36-2-2-2"`, ...) or a `WheelPattern`.
    - `pitch_error_deg`: optional per-tooth edge errors (deg, [n_teeth], e.g. from
      [`jaxengine.sensors.learn_pitch_errors`][]) used to correct `speed` and `angle_deg`.

    **Returns:** a [`jaxengine.sensors.WheelDecoding`][].

    **Raises:** `ValueError` for an unknown pattern, a pattern without a gap or with gaps that look
    alike, non-monotonic or non-finite times, or fewer edges than a revolution and a gap.

    !!! example
        ```python
        import jaxengine as je
        from jaxengine.sensors import synthetic_result
        res = synthetic_result(speed_rpm=600.0, ripple=0.15, n_cycles=3)
        tt = je.sensors.toothed_wheel(res, je.sensors.ToothedWheel("60-2", offset_deg=-84.0))
        dec = je.sensors.decode_wheel(tt.tooth_time, pattern="60-2")
        dec.tooth_index[dec.gap_index]          # all 0
        ```
    """
    pat = wheel_pattern(pattern)
    if not pat.has_gap:
        raise ValueError(
            f"pattern {pattern!r} has no gap, so teeth cannot be numbered from edge times: use a "
            "pattern with missing teeth such as '60-2'."
        )
    if _ambiguous(pat):
        raise ValueError(
            f"pattern {pattern!r}: its gaps look alike, so a revolution's start cannot be found "
            "from the crank alone; add a cam signal or use an asymmetric pattern."
        )
    t = check_edge_times(edge_times_s, pat)
    eps = np.zeros(pat.n_teeth)
    if pitch_error_deg is not None:
        eps = np.asarray(getattr(pitch_error_deg, "error_deg", pitch_error_deg), dtype=np.float64)
        if eps.shape != (pat.n_teeth,):
            raise ValueError(
                f"pitch_error_deg has shape {eps.shape}; pattern {pattern!r} has {pat.n_teeth} "
                "teeth: give one error per tooth (deg)."
            )
    r = _normalised_intervals(t)
    idx = _align(_classify(r, pat), pat)
    known = idx >= 0
    n = pat.n_teeth
    gap_index = np.nonzero(known & (pat.gap_before[np.maximum(idx, 0)] > 0))[0]

    # Speed (eq. 11) where this edge and the previous one are consecutive known teeth.
    prev = np.concatenate([[-1], idx[:-1]])
    consecutive = known & (prev >= 0) & (prev == (idx - 1) % n)
    k = np.maximum(idx, 0)
    kp = (k - 1) % n
    dtheta = (pat.gap_before[k] + 1) * pat.pitch_deg + eps[k] - eps[kp]
    dt = np.concatenate([[np.nan], np.diff(t)])
    speed = np.where(consecutive, np.deg2rad(dtheta) / dt, np.nan)

    # Revolutions count at every tooth 0; edges before the first tooth 0 belong to revolution -1.
    rev = np.cumsum(known & (idx == 0)) - 1
    angle = np.where(known, 360.0 * rev + pat.tooth_angle_deg[k] + eps[k], np.nan)
    rev = np.where(known, rev, -1)
    return WheelDecoding(
        time_s=t,
        tooth_index=idx,
        gap_index=gap_index,
        speed=speed,
        angle_deg=angle,
        revolution=rev,
        pattern=pat,
    )
