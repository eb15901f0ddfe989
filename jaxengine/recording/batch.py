"""Several recordings of one engine imported together: TDC from the motored ones for all.

The wheel angle of TDC is a property of how the wheel is mounted, the same in every recording
of an engine; motored records give it best (no combustion to confuse the thermodynamic method).
So the recordings are conditioned first, TDC is found on the motored ones and given, with the
spread between them as its uncertainty, to the fired ones whose compression peak lies where a
fired peak would (a wheel mounted anew moves TDC). Without a motored record of its mounting, a
fired record finds its own. Then the files of one mounting (`ImportOptions.shared_calibration`)
share one TDC and one transducer gain pooled over them (`shared_calibration`); each file's own
estimates stay in its `info` (`tdc_own_deg`, `gain_own_pa_per_v`, ...).
"""

import dataclasses
import os
from collections import defaultdict
from collections.abc import Callable, Sequence

import numpy as np

from jaxengine.simulator.spec import EngineSpec

from .errors import RecordingError
from .pipeline import (
    ImportedRecording,
    ImportOptions,
    calibrate_recording,
    condition_recording,
)
from .shared_calibration import (
    check_scope,
    feasible_tdc,
    gain_groups,
    gain_members,
    mounting_of,
    pooled_gain,
    pooled_tdc,
    tdc_clusters,
    with_gain,
)
from .tdc_calibration import compression_peak_deg


@dataclasses.dataclass(frozen=True)
class ImportErrorLine:
    """A recording that did not import: its file and the one-line reason (names the channel)."""

    path: str
    message: str


def import_recordings(
    sources: Sequence[str | os.PathLike],
    spec: EngineSpec,
    options: ImportOptions = ImportOptions(),
    *,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[ImportedRecording], list[ImportErrorLine]]:
    """Import recordings of one engine; the broken ones are reported, not raised.

    **Arguments:** the files, the engine `spec`, the `ImportOptions`, and `progress(done, total)`
    called after each file of each pass (two passes: conditioning, then calibration).

    **Returns:** `(imported, errors)`: the `ImportedRecording`s in the order given and one
    `ImportErrorLine` per broken file.

    !!! example
        ```python
        import os, tempfile
        import jaxengine as je
        from jaxengine.recording import import_recordings, synthetic_recording
        spec = je.presets.get("si-1cyl")
        folder = tempfile.mkdtemp()
        paths = [os.path.join(folder, n) for n in ("motored.txt", "fired.txt")]
        synthetic_recording(spec, paths[0], duration_s=0.2, heat_j=0.0)
        synthetic_recording(spec, paths[1], duration_s=0.2, heat_j=250.0)
        done, errors = import_recordings(paths, spec)
        [r.info["tdc_from"] for r in done]        # ['this record', 'motored records']
        ```
    """
    sources = [os.fspath(s) for s in sources]
    scope = check_scope(options.shared_calibration)
    total = 2 * len(sources)
    conditioned, errors = {}, {}

    for i, path in enumerate(sources):
        try:
            conditioned[i] = condition_recording(path, spec, options)
        except (RecordingError, ValueError, OSError) as e:
            errors[i] = ImportErrorLine(path, _line(e, path))
        if progress is not None:
            progress(i + 1, total)
    motored = [i for i, c in conditioned.items() if c.motored]
    imported: dict[int, ImportedRecording] = {}
    calibrated = len(sources) + len(errors)  # a file that failed its conditioning is done

    def step():
        nonlocal calibrated
        calibrated += 1
        if progress is not None:
            progress(calibrated, total)

    for i in motored:
        _calibrate(i, conditioned, spec, options, imported, errors, None, 0.0, sources)
        step()
    # only thermodynamic motored TDCs are shared: a peak-based one is no better than the fired own
    good = [imported[i] for i in motored if i in imported]
    tdc, tdc_std = _engine_tdc([r for r in good if r.info["tdc_method"] == "thermodynamic"])
    if options.tdc_angle_deg is not None:
        tdc, tdc_std = None, 0.0  # the user's value, applied by calibrate_recording
    for i in sorted(set(conditioned) - set(motored)):
        # a re-mounted wheel moves TDC: only a record whose compression peak lies where a fired
        # peak would (5-25 deg after the motored TDC, with margin) shares the motored TDC
        own = tdc is None or not _same_setup(conditioned[i].phase, tdc)
        given = (None, 0.0) if own else (tdc, tdc_std)
        _calibrate(i, conditioned, spec, options, imported, errors, *given, sources)
        step()
    if scope != "none":
        keys = {i: mounting_of(sources[i], conditioned[i].raw.roles, scope) for i in imported}
        _share_tdc(imported, conditioned, keys, spec, options)
        _share_gain(imported, keys)
    order = sorted(imported)
    return [imported[i] for i in order], [errors[i] for i in sorted(errors)]


_AFTER_TDC = (-5.0, 35.0)  # deg: where a fired compression peak lies after TDC, with margin


def _same_setup(phase, tdc: float) -> bool:
    after = (compression_peak_deg(phase) - tdc + 180.0) % 360.0 - 180.0
    return _AFTER_TDC[0] <= after <= _AFTER_TDC[1]


def _line(e: BaseException, path: str) -> str:
    text = str(e).splitlines()[0] if str(e) else type(e).__name__
    return text if text.startswith(path) else f"{path}: {text}"


def _calibrate(i, conditioned, spec, options, imported, errors, tdc, tdc_std, sources):
    try:
        rec = calibrate_recording(
            conditioned[i], spec, options, tdc_angle_deg=tdc, tdc_angle_std_deg=tdc_std
        )
    except (RecordingError, ValueError) as e:
        errors[i] = ImportErrorLine(sources[i], _line(e, sources[i]))
        return
    if tdc is not None:
        rec = dataclasses.replace(rec, info={**rec.info, "tdc_from": "motored records"})
    imported[i] = rec


def _engine_tdc(motored: list[ImportedRecording]) -> tuple[float | None, float]:
    """The engine's TDC angle from its motored records: their median, and the spread between
    them (their standard deviation; one record: its own uncertainty)."""
    if not motored:
        return None, 0.0
    angles = np.array([float(r.calibration.tdc_angle_deg) for r in motored])
    if angles.size == 1:
        return float(angles[0]), float(motored[0].calibration.tdc_angle_std_deg)
    return float(np.median(angles)), float(np.std(angles, ddof=1))


def _share_tdc(imported, conditioned, keys, spec, options) -> None:
    """The fired records of one mounting that found their own TDC recalibrated on the TDC pooled
    over them (those whose compression peak agrees with it); a record the pooled TDC does not
    calibrate keeps its own."""
    groups = defaultdict(list)
    for i, rec in imported.items():
        if rec.info["tdc_from"] == "this record" and not conditioned[i].motored:
            groups[keys[i]].append(i)
    for members in groups.values():
        angles = [float(imported[i].calibration.tdc_angle_deg) for i in members]

        def consistent(j, tdc, members=members):
            return _same_setup(conditioned[members[j]].phase, tdc)

        peaks = [compression_peak_deg(conditioned[i].phase) for i in members]
        # one TDC that every record's peak allows; else clusters of records that agree
        one = len(members) >= 2 and feasible_tdc(angles, peaks, _AFTER_TDC) is not None
        clusters = [list(range(len(members)))] if one else tdc_clusters(angles, consistent)
        for cluster in clusters:
            idx = [members[j] for j in cluster]
            own = [imported[i].calibration for i in idx]
            tdc, std = pooled_tdc(
                [float(c.tdc_angle_deg) for c in own], [float(c.tdc_angle_std_deg) for c in own]
            )
            moved = feasible_tdc([angles[j] for j in cluster], [peaks[j] for j in cluster])
            tdc = tdc if moved is None else moved
            for i, c in zip(idx, own, strict=True):
                try:
                    rec = calibrate_recording(
                        conditioned[i], spec, options, tdc_angle_deg=tdc, tdc_angle_std_deg=std
                    )
                except (RecordingError, ValueError):
                    continue  # the pooled TDC does not calibrate it: its own stays
                info = {
                    **rec.info,
                    "tdc_from": f"pooled over {len(idx)} records",
                    "tdc_method": "pooled",
                    "tdc_own_deg": float(c.tdc_angle_deg),
                    "tdc_own_std_deg": float(c.tdc_angle_std_deg),
                    "tdc_own_method": imported[i].info["tdc_method"],
                }
                imported[i] = dataclasses.replace(rec, info=info)


def _share_gain(imported, keys) -> None:
    """The records of one mounting and one TDC rescaled to the gain pooled over them."""
    for group in gain_groups(imported, keys):
        gains = np.array([float(imported[i].calibration.pressure_gain_pa_per_v) for i in group])
        join = gain_members(gains)
        idx = [i for i, j in zip(group, join, strict=True) if j]
        if len(idx) < 2:
            continue
        n = [int(np.sum(imported[i].result.cycle_valid)) for i in idx]
        gain, std = pooled_gain(gains[join], n)
        for i in idx:
            imported[i] = with_gain(imported[i], gain, std, len(idx))
