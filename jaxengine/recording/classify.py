"""Which channel is which, from the signals alone: wheel, encoder, index, cam, pressure or other.

- a toothed wheel: many edges at a regular pitch with a periodic gap (a period `gap ratio`
  times the local median); the same without a gap is an encoder;
- an index or cam pulse: a two-level signal with few edges, once per revolution (index) or per
  two revolutions (cam), told apart by the wheel's revolutions or the pressure's cycles;
- a cylinder pressure: smooth, one dominant peak per cycle, skewed to positive values;
- anything else (and any flat channel) is "other".

Every guess leaves a note with its evidence. Two channels that fit one role equally (two wheels,
two index pulses) raise `RecordingError` asking for `--columns`: the reader never picks one.
"""

import numpy as np

from .checks import ChannelStats, channel_problem
from .errors import RecordingError


MIN_EDGES = 30
"""A wheel or encoder shows at least this many rising edges in the recording."""
GAP_RATIO = 1.5
"""A tooth period this many times its neighbours' median is a gap (missing teeth)."""
_SINGLE = ("wheel", "encoder", "index", "cam")  # roles a recording has at most one channel of


def schmitt(x: np.ndarray, low: float, high: float) -> np.ndarray:
    """The two-level state of `x` through a hysteresis comparator: 1 from a sample above `high`
    until one below `low`, then 0 [n] int8 (starting from the first sample beyond either).

    !!! example
        ```python
        import numpy as np
        from jaxengine.recording import schmitt
        schmitt(np.array([0.0, 0.6, 0.9, 0.5, 0.2, 0.5]), 0.3, 0.7)   # [0, 0, 1, 1, 0, 0]
        ```
    """
    x = np.asarray(x)
    s = np.where(x > high, 1, np.where(x < low, 0, -1)).astype(np.int8)
    known = s >= 0
    if not known.any():
        return np.zeros(x.shape, np.int8)
    idx = np.where(known, np.arange(x.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = s[idx]
    out[: np.argmax(known)] = s[np.argmax(known)]
    return out


def _rising(x: np.ndarray, low_frac: float, high_frac: float, base: float, top: float):
    lo, hi = base + low_frac * (top - base), base + high_frac * (top - base)
    return np.flatnonzero(np.diff(schmitt(x, lo, hi)) == 1) + 1


def _describe(x: np.ndarray, rate_hz: float, st: ChannelStats) -> dict:
    """The features the roles are told by."""
    a, b = st.band
    span = b - a
    lo_f = float(np.mean(x < a + 0.25 * span))
    hi_f = float(np.mean(x > b - 0.25 * span))
    mid_f = max(0.0, 1.0 - lo_f - hi_f)
    f = {"lo_f": lo_f, "hi_f": hi_f, "crisp": mid_f < 0.5 * min(lo_f, hi_f) + 1e-12}
    edges = _rising(x, 0.35, 0.65, a, b)
    f["edges"] = edges
    d = x - x.mean()
    d2 = d * d
    var = float(d2.mean())
    f["skew"] = float(np.mean(d2 * d)) / var**1.5 if var > 0 else 0.0  # d * d * d: no pow
    base = float(np.partition(x, x.size // 2)[x.size // 2])  # the median
    f["peaks"] = _rising(x, 0.15, 0.3, base, b) if b > base else np.zeros(0, np.int64)
    f["wheel"] = _wheel(edges, rate_hz) if edges.size >= MIN_EDGES else None
    return f


def _wheel(edges: np.ndarray, rate_hz: float) -> dict | None:
    """Regular edges with or without a periodic gap: teeth between gaps, gap ratio, speed."""
    from scipy.ndimage import median_filter  # imported on use: keeps the CLI's start short

    period = np.diff(edges).astype(np.float64)
    ratio = period / median_filter(period, size=9, mode="nearest")
    gap = ratio > GAP_RATIO
    teeth = ratio[~gap]
    spread = float(np.subtract(*np.quantile(teeth, [0.9, 0.1]))) if teeth.size else np.inf
    if spread > 0.3:  # neighbouring periods differ by 30 %: not a wheel's pitch
        return None
    at = np.flatnonzero(gap)
    tooth_s = float(np.mean(period[~gap])) / rate_hz
    if at.size == 0:
        return {"gaps": 0, "per_rev": None, "ratio": None, "tooth_s": tooth_s, "n": edges.size}
    regular = _periodic(np.diff(at)) if at.size >= 3 else None
    per_rev = None if regular is None else int(sum(regular))
    return {
        "gaps": int(at.size),
        "per_rev": per_rev,
        "ratio": float(np.median(ratio[gap])),
        "tooth_s": tooth_s,
        "n": edges.size,
        "runs": regular,
        "rev_s": None if per_rev is None else float(np.mean(period)) * per_rev / rate_hz,
    }


def _periodic(between: np.ndarray) -> tuple[int, ...] | None:
    """The run of teeth between gaps that repeats at least twice (one run: a single gap)."""
    for p in range(1, 5):
        if between.size >= 2 * p and all(
            np.all(between[i::p] == between[i]) for i in range(min(p, between.size))
        ):
            return tuple(int(v) for v in between[:p])
    return None


def _pressure_like(f: dict) -> bool:
    """Smooth (not two-level), high for a short part of each cycle: skewed to positive values.
    A wheel or encoder signal, two-level or a symmetric inductive wave, has a skew near 0."""
    many = f["edges"].size >= MIN_EDGES
    skewed = f["skew"] > (0.8 if many else 0.3)  # many peaks: tell it from a sine-like wheel
    return not f["crisp"] and skewed and f["peaks"].size >= 1 and f["hi_f"] < 0.35


def classify_channels(
    time_s: np.ndarray,
    channels: dict[str, np.ndarray],
    *,
    path: str = "<channels>",
    stats: dict[str, ChannelStats] | None = None,
) -> tuple[dict[str, str], list[str]]:
    """The role of each channel, told from its signal, and a note per guess saying why.

    `time_s` [n] (s), `channels` name -> samples [n]; `stats`, when given, is filled with each
    channel's `ChannelStats` for the checks to reuse. Returns `(roles, notes)`.

    **Raises:** `RecordingError` when two channels fit one of the roles wheel, encoder, index or
    cam equally, asking for the columns to be named.

    !!! example
        ```python
        import numpy as np
        from jaxengine.recording import classify_channels
        t = np.arange(50_000) / 1e5                       # 0.5 s at 100 kHz
        ang = 360 * 50 * t % 360                          # 3000 rpm
        tooth = (ang // 6).astype(int)
        wheel = np.where((tooth < 58) & (ang % 6 < 3), 4.5, -0.8)    # a 60-2 wheel
        cyc = 360 * 50 * t % 720
        p = 1 + 3 * np.exp(-(((cyc - 370) / 25) ** 2))   # a peak per 720 deg
        roles, notes = classify_channels(t, {"a": wheel, "b": p})
        roles                                             # {'a': 'wheel', 'b': 'pressure'}
        ```
    """
    time_s = np.asarray(time_s, dtype=np.float64)
    rate = (len(time_s) - 1) / (time_s[-1] - time_s[0]) if len(time_s) > 1 else 1.0
    roles, notes, feats = {}, [], {}
    for name, x in channels.items():
        x = np.asarray(x, dtype=np.float64)
        st = ChannelStats(x)
        if stats is not None:
            stats[name] = st
        problem = channel_problem(x, "other", stats=st)
        if problem is not None and not problem.startswith("saturated"):
            roles[name] = "other"
            notes.append(f"{name}: {problem}: not classified")
            continue
        f = feats[name] = _describe(x, rate, st)
        w = f["wheel"]
        if _pressure_like(f):
            roles[name] = "pressure"
        elif w is not None and w["gaps"]:
            roles[name] = "wheel"
        elif w is not None:
            roles[name] = "encoder"
        elif f["crisp"] and 1 <= f["edges"].size < MIN_EDGES:
            roles[name] = "index"  # or cam: settled below against the revolutions
        else:
            roles[name] = "other"
    _teeth_beside_pressure(roles, feats)
    _pulses_beside_teeth(roles, feats)
    revs, rev_how = _revolutions(roles, feats)
    pressure = [k for k, r in roles.items() if r == "pressure"]
    cycles = feats[pressure[0]]["peaks"].size if pressure else None
    for name, role in roles.items():
        if name not in feats:
            continue
        f = feats[name]
        if role == "index":
            roles[name], why = _index_or_cam(f["edges"].size, revs, rev_how, cycles)
            notes.append(f"{name} -> {roles[name]}: a two-level pulse, {why}")
        elif role in ("wheel", "encoder"):
            notes.append(f"{name} -> {role}: {_wheel_text(f['wheel'])}")
        elif role == "pressure":
            notes.append(f"{name} -> pressure: {_pressure_text(f, revs)}")
        else:
            notes.append(
                f"{name} -> other: {f['edges'].size} edges, skew {f['skew']:.1f}; "
                "neither a wheel, an encoder, a pulse nor a pressure trace"
            )
    for role in _SINGLE:
        twice = [k for k, r in roles.items() if r == role]
        if len(twice) > 1:
            raise RecordingError(
                path,
                f"channels {', '.join(repr(k) for k in twice)} all look like the {role} signal",
                fix="name the columns with --columns (e.g. time,wheel,pressure; '-' skips one)",
            )
    if len(pressure) > 1:
        notes.append(
            f"{len(pressure)} channels look like cylinder pressure ({', '.join(pressure)}): "
            "taken as cylinders 1..n in column order; name them with --columns if not"
        )
    return roles, notes


def _teeth_beside_pressure(roles: dict, feats: dict) -> None:
    """Of pressure-like channels, one with 8x the peaks of another and a regular pitch is a
    wheel or encoder (a slow wheel's teeth look like narrow peaks); cylinders share a count."""
    press = [k for k, r in roles.items() if r == "pressure"]
    if len(press) < 2:
        return
    fewest = max(1, min(feats[k]["peaks"].size for k in press))
    for k in press:
        w = feats[k]["wheel"]
        if w is not None and feats[k]["peaks"].size >= 8 * fewest:
            roles[k] = "wheel" if w["gaps"] else "encoder"


def _pulses_beside_teeth(roles: dict, feats: dict) -> None:
    """A regular two-level channel with under a quarter of the edges of the busiest wheel or
    encoder is its index or cam pulse (a long recording gives an index many edges too)."""
    toothed = [k for k, r in roles.items() if r in ("wheel", "encoder")]
    if len(toothed) < 2:
        return
    most = max(feats[k]["edges"].size for k in toothed)
    for k in toothed:
        if feats[k]["crisp"] and feats[k]["edges"].size < most / 4:
            roles[k] = "index"  # index or cam: settled against the revolutions


def _revolutions(roles: dict, feats: dict) -> tuple[float | None, str]:
    for name, role in roles.items():
        w = feats[name]["wheel"] if name in feats else None
        if role == "wheel" and w is not None and w["per_rev"]:
            return w["n"] / w["per_rev"], f"the wheel {name}"
    return None, ""


def _index_or_cam(n: int, revs: float | None, how: str, cycles: int | None) -> tuple[str, str]:
    if revs is not None and revs >= 1.5:
        per = revs / n
        role = "cam" if abs(per - 2.0) < abs(per - 1.0) else "index"
        return role, f"{n} pulses in {revs:.1f} revolutions of {how}"
    if cycles:
        per = n / cycles
        role = "cam" if abs(per - 1.0) < abs(per - 2.0) else "index"
        return role, f"{n} pulses for {cycles} pressure peaks"
    return "index", f"{n} pulses and nothing to count revolutions by: index, or a cam"


def _wheel_text(w: dict) -> str:
    if not w["gaps"]:
        return (
            f"{w['n']} regular rising edges (period {1e6 * w['tooth_s']:.0f} us), no gap: "
            "an encoder (lines per revolution not known from the signal)"
        )
    if w["per_rev"] is None:
        return (
            f"{w['n']} rising edges at a regular pitch and {w['gaps']} gap(s) (ratio "
            f"{w['ratio']:.1f}) not at a steady spacing (too short, or a stall?): a gap wheel"
        )
    runs = w["runs"]
    if len(runs) == 1:
        miss = max(1, round(w["ratio"] - 1.0))
        kind = f"a {w['per_rev'] + miss}-{miss} wheel?"
    else:
        kind = f"a multi-gap wheel (teeth between gaps {'-'.join(map(str, runs))})"
    rpm = f", about {60.0 / w['rev_s']:.0f} rpm"  # edge intervals per revolution, gaps included
    return (
        f"{w['n']} rising edges, {w['per_rev']} teeth per revolution between gaps "
        f"(ratio {w['ratio']:.1f}): {kind}{rpm}"
    )


def _pressure_text(f: dict, revs: float | None) -> str:
    n = f["peaks"].size
    per = f", {revs / n:.1f} revolutions per peak" if revs and n else ""
    one = " (only one: too short a recording?)" if n == 1 else ""
    return f"smooth, {n} peaks{one}{per}, skew {f['skew']:.1f}"
