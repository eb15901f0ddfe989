"""The recordings' TDC as a twin unknown: one angle shift per mounting (folder).

An importer finds the wheel angle of firing TDC from a motored record (thermodynamic, to a few
tenths of a degree) or, without one, from where the fired pressure peaks lie (a few degrees:
`jaxengine.recording.shared_calibration`). An error of a few degrees there moves the whole
measured trace against the piston's volume: the compression and expansion no longer match any
compression ratio, and the fitted one drifts to its bound to make up for it. The twin therefore
carries the measurement's angle frame: its cycle, shifted by `tdc_shift_deg` of the record's
mounting, is what is compared with the measured trace (pressure and speed ripple alike, both on
the wheel's angle). A positive shift means the measured trace lags the engine: what the import
puts at angle theta happened at theta - shift after firing TDC.
"""

import os

import jax.numpy as jnp
import numpy as np


SCOPES = ("per-folder", "engine", "none")
"""`identify_engine(tdc_shift=...)`: one shift per folder of the records' files (a mounting of
the wheel and transducer), one for all records, or none (the import's TDC as it is)."""


def tdc_groups(names, scope="per-folder"):
    """(group index [n] int, -1 where none; group labels) of records named `names`.

    "per-folder" groups by the folder of each name (a file path; names without a folder form
    one group), "engine" puts every record in one group, "none" in none.

    !!! example
        ```python
        from fit.twin.tdc import tdc_groups
        tdc_groups(["/d/E5/a.gz", "/d/E10/b.gz", "/d/E5/c.gz"])   # ([0, 1, 0], ('E5', 'E10'))
        ```
    """
    if scope not in SCOPES:
        raise ValueError(f"tdc_shift={scope!r}: use one of {', '.join(SCOPES)}.")
    if scope == "none":
        return np.full(len(names), -1, int), ()
    if scope == "engine":
        return np.zeros(len(names), int), ("engine",)
    folders = [os.path.basename(os.path.dirname(str(n))) or "records" for n in names]
    labels = tuple(dict.fromkeys(folders))
    return np.array([labels.index(f) for f in folders], int), labels


def shift_angle(trace, shift_deg):
    """A periodic cycle [..., S] on a uniform grid over 720 deg, moved later by `shift_deg`
    (deg, a scalar or [..., 1] per cycle, differentiable): the value at theta is the input's at
    theta - shift (linear interpolation, wrapping round the cycle).

    !!! example
        ```python
        import numpy as np
        from fit.twin.tdc import shift_angle
        th = np.arange(-360.0, 360.0, 1.0)
        p = np.exp(-((th / 20.0) ** 2))                    # peak at 0 deg
        float(th[np.argmax(np.asarray(shift_angle(p, 3.0)))])   # 3.0
        ```
    """
    tr = jnp.asarray(trace)
    s = tr.shape[-1]
    pos = jnp.broadcast_to((jnp.arange(s) - jnp.asarray(shift_deg) * s / 720.0) % s, tr.shape)
    i0 = jnp.floor(pos)
    frac = pos - i0
    i0 = i0.astype(int) % s
    i1 = (i0 + 1) % s
    at = lambda i: jnp.take_along_axis(tr, i, axis=-1)
    return (1.0 - frac) * at(i0) + frac * at(i1)
