"""Several angle-domain files of one engine imported together: TDC from the motored ones for all.

As for time-domain recordings (`batch`): the motored files give the file angle of TDC best (no
combustion to confuse the thermodynamic method); a fired file whose compression peak lies where
a fired peak would for it (-5..35 deg after) is given their TDC, the spread between them as its
uncertainty. Without a motored file a fired one keeps its own (`calibrate_angle_recording`).
"""

import dataclasses
import os
from collections.abc import Sequence

import numpy as np

from jaxengine.simulator.spec import EngineSpec

from .angle_axis import read_angle_recording
from .angle_import import AngleOptions, calibrate_angle_recording
from .batch import ImportErrorLine
from .errors import RecordingError
from .pipeline import ImportedRecording


def angle_summary_line(rec: ImportedRecording) -> str:
    """One line: file, cycles, rpm, motored or fired, TDC (file angle), pegging, IMEP.

    !!! example
        ```python
        from jaxengine.recording.angle_batch import angle_summary_line
        # angle_summary_line(rec) -> 'motored.txt: 3/3 cycles, 1500 rpm (given), motored, ...'
        ```
    """
    r, c, i = rec.result, rec.calibration, rec.info
    valid = int(np.sum(r.cycle_valid))
    imep = float(np.nanmean(np.where(r.cycle_valid[:, None], r.imep_pa, np.nan))) / 1e5
    kind = "motored" if i["motored"] else "fired"
    window = " (partial window)" if i["partial"] else ""
    return (
        f"{i['name']}: {valid}/{r.n_cycles} cycles{window}, {i['speed_rpm']:.0f} rpm "
        f"({i['speed_from']}), {kind}, TDC at file angle {float(c.tdc_angle_deg):.2f} ± "
        f"{float(c.tdc_angle_std_deg):.2f}° ({i['tdc_method']}), "
        f"{'pegged' if i['pegged'] else 'absolute'} "
        f"(polytropic check {i['polytropic_offset_pa'] / 1e5:+.2f} bar), IMEP {imep:.2f} bar"
    )


def import_angle_recordings(
    sources: Sequence[str | os.PathLike],
    spec: EngineSpec,
    options: AngleOptions = AngleOptions(),
) -> tuple[list[ImportedRecording], list[ImportErrorLine]]:
    """Import angle-domain files of one engine: the motored ones first, their TDC (median, with
    the spread between them) given to the fired ones whose compression peak agrees with it.

    **Returns:** `(imported, errors)` as `import_recordings` does: the `ImportedRecording`s in
    the order given, one `ImportErrorLine` per broken file.

    !!! example
        ```python
        import os, tempfile
        import jaxengine as je
        from jaxengine.recording.angle_batch import import_angle_recordings
        from jaxengine.recording.synthetic_angle import write_angle_recording
        spec, folder = je.presets.get("si-1cyl"), tempfile.mkdtemp()
        paths = [os.path.join(folder, n) for n in ("motored.txt", "fired.txt")]
        write_angle_recording(spec, paths[0], heat_j=0.0, tdc_file_deg=1.5)
        write_angle_recording(spec, paths[1], heat_j=250.0, tdc_file_deg=1.5)
        done, errors = import_angle_recordings(paths, spec)
        [r.info["tdc_from"] for r in done]        # ['this record', 'motored records']
        ```
    """
    sources = [os.fspath(s) for s in sources]
    read, errors, done = {}, {}, {}
    for i, path in enumerate(sources):
        try:
            read[i] = read_angle_recording(
                path,
                columns=options.columns,
                channel_map=options.channel_map,  # type: ignore[arg-type]
                speed_rpm=options.speed_rpm,
                angle_zero_deg=options.angle_zero_deg,
            )
        except (RecordingError, ValueError, OSError) as e:
            errors[i] = ImportErrorLine(path, _line(e, path))

    def calibrate(i, **kw):
        try:
            done[i] = calibrate_angle_recording(read[i], spec, options, **kw)
        except (RecordingError, ValueError) as e:
            errors[i] = ImportErrorLine(sources[i], _line(e, sources[i]))

    for i in read:
        calibrate(i)
    motored = [i for i in done if done[i].info["motored"]]
    good = [done[i] for i in motored if done[i].info["tdc_method"] == "thermodynamic"]
    if good and options.angle_zero_deg is None:
        angles = np.array([float(r.calibration.tdc_angle_deg) for r in good])
        tdc = float(np.median(angles))
        std = (
            float(np.std(angles, ddof=1))
            if angles.size > 1
            else float(good[0].calibration.tdc_angle_std_deg)
        )
        for i in [i for i in done if i not in motored]:
            peak = float(done[i].result.pmax_deg.mean()) + float(done[i].calibration.tdc_angle_deg)
            if -5.0 <= peak - tdc <= 35.0 and read[i].angle_zero_deg is None:
                own = done[i]
                calibrate(i, tdc_deg=tdc, tdc_std_deg=std, tdc_from="motored records")
                info = dict(done[i].info)
                info["tdc_own_deg"] = float(own.calibration.tdc_angle_deg)
                info["tdc_own_method"] = own.info["tdc_method"]
                done[i] = dataclasses.replace(done[i], info=info)
    return [done[i] for i in sorted(done)], [errors[i] for i in sorted(errors)]


def _line(e: BaseException, path: str) -> str:
    text = str(e).splitlines()[0] if str(e) else type(e).__name__
    return text if text.startswith(path) else f"{path}: {text}"
