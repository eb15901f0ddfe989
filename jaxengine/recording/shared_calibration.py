"""One TDC angle and one transducer gain for the recordings of one mounting, pooled over them.

The wheel angle of TDC and the transducer's gain do not change between files recorded in one
mounting (one folder, one day, the same channels), but each file's own estimate scatters about
them: the gain, pegged on each file's own exhaust stroke, by 5-20 % between repeats of the
genset recordings, and IMEP with it. Pooled over the mounting's files the scatter averages out:

- TDC: the fired records that found their own share the circular median of their estimates,
  moved to where every record's compression peak allows it (a fired peak lies from 5 deg
  before to 35 deg after TDC: the lightest load bounds TDC from above, `feasible_tdc`); where no
  one TDC fits them all, the records that agree with the median of those left form clusters
  (`tdc_clusters`). A motored TDC is already shared by `import_recordings`. Its uncertainty:
  the median's standard error and the files' median own uncertainty (the part pooling does not
  average, e.g. a fired peak's lead), together.
- gain: from all the files' exhaust references together, p_ref / (the cycle-weighted mean of
  the files' reference voltages above the zero), over the files that share a TDC (within
  0.5 deg); a file whose own gain is more than 30 % (and 4 robust deviations) from the others'
  keeps its own. Its uncertainty: the reference level's (`je.analysis.REFERENCE_LEVELS_PA`)
  and the spread between files over the square root of their number.

`ImportOptions.shared_calibration` says which files form a mounting (`SCOPES`).
"""

import dataclasses
import os
from collections import defaultdict

import numpy as np

from jaxengine import analysis

from .pipeline import ImportedRecording


SCOPES = ("per-folder", "all", "none")
"""`ImportOptions.shared_calibration`: a mounting is the files of one folder with the same
channels ("per-folder"), every file with the same channels ("all"), or each file alone ("none":
only a motored TDC is shared, as `import_recordings` does in every scope)."""

_GAIN_OUTLIER = 0.3  # relative deviation of a file's gain that keeps it out of the pool
_TDC_TOGETHER_DEG = 0.5


def check_scope(scope: str) -> str:
    """`scope` when it is one of `SCOPES`, else a ValueError naming the choices.

    !!! example
        ```python
        from jaxengine.recording.shared_calibration import check_scope
        check_scope("per-folder")       # 'per-folder'
        ```
    """
    if scope not in SCOPES:
        raise ValueError(f"shared_calibration={scope!r}: use one of {', '.join(SCOPES)}")
    return scope


def mounting_of(path: str, roles: dict, scope: str) -> tuple | None:
    """The key of the mounting a recording at `path` with channel `roles` belongs to under
    `scope`; None under "none".

    !!! example
        ```python
        from jaxengine.recording.shared_calibration import mounting_of
        roles = {"col1": "wheel", "col2": "pressure"}
        mounting_of("/a/run1.txt", roles, "per-folder") == mounting_of("/a/run2.txt", roles,
                                                                       "per-folder")   # True
        ```
    """
    if check_scope(scope) == "none":
        return None
    folder = os.path.dirname(os.path.abspath(path)) if scope == "per-folder" else ""
    return (folder, tuple(sorted((str(k), str(v)) for k, v in roles.items())))


def circular_median_deg(angles) -> float:
    """Median (deg, 0..360) of wheel angles about the first one, so 359 and 1 deg give 0.

    !!! example
        ```python
        from jaxengine.recording.shared_calibration import circular_median_deg
        circular_median_deg([359.0, 1.0, 0.5])      # 0.5
        ```
    """
    a = np.asarray(angles, np.float64)
    rel = (a - a[0] + 180.0) % 360.0 - 180.0
    return float((a[0] + np.median(rel)) % 360.0)


def pooled_tdc(angles_deg, stds_deg) -> tuple[float, float]:
    """(TDC, its standard uncertainty) in deg of one mounting from its files' own estimates:
    their circular median, and the median's standard error (1.2533 s / sqrt(n)) with the files'
    median own uncertainty (not averaged: a systematic part such as a fired peak's lead).

    !!! example
        ```python
        from jaxengine.recording.shared_calibration import pooled_tdc
        pooled_tdc([78.2, 79.0, 78.6, 80.1], [6.0, 6.0, 6.0, 6.0])   # (78.8, ~6.0)
        ```
    """
    a = np.asarray(angles_deg, np.float64)
    med = circular_median_deg(a)
    rel = (a - med + 180.0) % 360.0 - 180.0
    spread = float(np.std(rel, ddof=1)) if a.size > 1 else 0.0
    own = float(np.median(np.asarray(stds_deg, np.float64)))
    return med, float(np.hypot(1.2533 * spread / np.sqrt(a.size), own))


def pooled_gain(gains, n_cycles, reference: str = "exhaust") -> tuple[float, float]:
    """(gain, its standard uncertainty) in Pa/V of one transducer from its files' own gains
    [k] (Pa/V, each p_ref over its cycles' mean reference voltage) and their cycle counts [k]:
    p_ref over the cycle-weighted mean reference voltage of all files together. The uncertainty
    holds the reference level's (`je.analysis.REFERENCE_LEVELS_PA`) and the spread of the files'
    reference voltages over sqrt(k).

    !!! example
        ```python
        from jaxengine.recording.shared_calibration import pooled_gain
        g, s = pooled_gain([1.1e6, 1.3e6, 1.2e6], [11, 12, 11])      # ~1.20e6, ~0.08e6 Pa/V
        ```
    """
    g = np.asarray(gains, np.float64)
    n = np.asarray(n_cycles, np.float64)
    du = 1.0 / g  # each file's reference voltage per Pa of the reference level
    mean = float(np.sum(n * du) / np.sum(n))
    level, level_std = analysis.REFERENCE_LEVELS_PA[reference]
    between = float(np.std(du, ddof=1)) / mean if g.size > 1 else 0.0
    rel = np.hypot(level_std / level, between / np.sqrt(g.size))
    return 1.0 / mean, float(rel / mean)


def gain_members(gains) -> np.ndarray:
    """Which of the files' own gains [k] (Pa/V) join the pooled gain: all but those more than
    30 % and 4 robust standard deviations (1.4826 x MAD) from the median (a changed amplifier
    range, a broken reference).

    !!! example
        ```python
        from jaxengine.recording.shared_calibration import gain_members
        gain_members([1.1e6, 1.2e6, 1.15e6, 2.4e6]).tolist()     # [True, True, True, False]
        ```
    """
    g = np.asarray(gains, np.float64)
    rel = g / np.median(g) - 1.0
    mad = 1.4826 * float(np.median(np.abs(rel - np.median(rel))))
    return np.abs(rel) <= max(_GAIN_OUTLIER, 4.0 * mad)


def with_gain(rec: ImportedRecording, gain: float, gain_std: float, shared: int):
    """`rec` with its pressure, IMEP and peak pressure rescaled to transducer gain `gain`
    (Pa/V, with its uncertainty), shared by `shared` files; its own gain kept in `info`."""
    own = float(rec.calibration.pressure_gain_pa_per_v)
    r = gain / own
    res = rec.result
    result = dataclasses.replace(
        res, pressure=res.pressure * r, imep_pa=res.imep_pa * r, pmax_pa=res.pmax_pa * r
    )
    cal = dataclasses.replace(
        rec.calibration,
        pressure_gain_pa_per_v=np.float64(gain),
        pressure_gain_std_pa_per_v=np.float64(gain_std),
    )
    info = {
        **rec.info,
        "gain_own_pa_per_v": own,
        "gain_own_std_pa_per_v": float(rec.calibration.pressure_gain_std_pa_per_v),
        "gain_shared_by": int(shared),
    }
    return dataclasses.replace(rec, result=result, calibration=cal, info=info)


def feasible_tdc(own_deg, peak_deg, after_deg=(-5.0, 35.0)) -> float | None:
    """One TDC (wheel deg) for fired records of one mounting: the circular median of their own
    estimates `own_deg` [k], moved into the range where every record's compression peak
    `peak_deg` [k] lies `after_deg` after it (a fired peak follows TDC by more at a higher
    load, so the lightest load bounds it from above and the heaviest from below); None when no
    TDC fits them all (another mounting among them).

    !!! example
        ```python
        from jaxengine.recording.shared_calibration import feasible_tdc
        # own estimates from the peak less 15 deg; the light-load peak at 72 bounds TDC by 77
        feasible_tdc([78.0, 79.0, 57.0], [93.0, 94.0, 72.0])       # 77.0
        ```
    """
    med = circular_median_deg(own_deg)
    rel = (np.asarray(peak_deg, np.float64) - med + 180.0) % 360.0 - 180.0
    lo, hi = float(np.max(rel)) - after_deg[1], float(np.min(rel)) - after_deg[0]
    if lo > hi:
        return None
    return float((med + min(max(0.0, lo), hi)) % 360.0)


def tdc_clusters(angles_deg, consistent) -> list[list[int]]:
    """Groups of file indices sharing one TDC: the files consistent (`consistent(i, tdc)`) with
    the circular median of those left, repeated while two or more remain and agree."""
    left = list(range(len(angles_deg)))
    out = []
    while len(left) >= 2:
        med = circular_median_deg([angles_deg[i] for i in left])
        members = [i for i in left if consistent(i, med)]
        if len(members) < 2:
            break
        out.append(members)
        left = [i for i in left if i not in members]
    return out


def gain_groups(
    recs: dict[int, ImportedRecording], keys: dict[int, tuple | None]
) -> list[list[int]]:
    """Files of one mounting key whose TDC angles agree within 0.5 deg, in groups of two or more
    (chained in angle order)."""
    by_key = defaultdict(list)
    for i, rec in recs.items():
        if keys.get(i) is not None:
            by_key[keys[i]].append(i)
    out = []
    for members in by_key.values():
        members.sort(key=lambda i: float(recs[i].calibration.tdc_angle_deg) % 360.0)
        group = members[:1]
        for a, b in zip(members, members[1:], strict=False):
            da = float(recs[b].calibration.tdc_angle_deg) - float(recs[a].calibration.tdc_angle_deg)
            if abs((da + 180.0) % 360.0 - 180.0) <= _TDC_TOGETHER_DEG:
                group.append(b)
            else:
                out.append(group)
                group = [b]
        out.append(group)
    return [g for g in out if len(g) >= 2]
