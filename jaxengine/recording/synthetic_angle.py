"""An angle-domain file with a known answer: pressure per crank-angle step of a synthetic engine.

What an indicating system exports (angle, pressure cycle after cycle) for a single-cylinder engine
whose firing TDC lies at a known file angle, so that the angle-domain import can be checked
against the truth without real data.
"""

import os

import numpy as np

from jaxengine.recording.synthetic import spec_cycle
from jaxengine.simulator.spec import EngineSpec


def write_angle_recording(
    spec: EngineSpec,
    path: str | os.PathLike,
    *,
    heat_j: float = 250.0,
    tdc_file_deg: float = 0.0,
    n_cycles: int = 3,
    step_deg: float = 0.5,
    start_deg: float = -360.0,
    window_deg: tuple[float, float] | None = None,
    layout: str = "long",
    unit: str = "bar",
    offset_bar: float = 0.0,
    noise_bar: float = 0.0,
    speed_rpm: float = 2000.0,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Write `n_cycles` synthetic cycles of `spec`'s engine as tab-separated text, no header.

    The file's angle runs from `start_deg` over 720 deg per cycle (or over `window_deg` only, e.g.
    an IVC..EVO window); firing TDC lies at file angle `tdc_file_deg`. `layout` "long" writes
    angle and pressure with the angle repeating each cycle, "wide" one angle column and one
    column per cycle, "continuous" the angle running on over the cycles. The pressure is in
    `unit` ("bar" or "Pa"), `offset_bar` added (a trace not pegged), with Gaussian noise.

    **Returns:** `{"angle_deg" [n], "pressure_pa" [n_cycles, n]}` as written (Pa, before the
    offset and unit).

    !!! example
        ```python
        import os, tempfile
        import jaxengine as je
        from jaxengine.recording.synthetic_angle import write_angle_recording
        path = os.path.join(tempfile.mkdtemp(), "fired.txt")
        out = write_angle_recording(je.presets.get("si-1cyl"), path, tdc_file_deg=1.0)
        out["pressure_pa"].shape        # (3, 1440)
        ```
    """
    rng = np.random.default_rng(seed)
    if window_deg is None:
        angle = start_deg + np.arange(int(round(720.0 / step_deg))) * step_deg
    else:
        angle = np.arange(window_deg[0], window_deg[1] + 0.5 * step_deg, step_deg)
    fine, fine_pressure = spec_cycle(spec, heat_j, speed_rpm)
    true = (angle - tdc_file_deg + 360.0) % 720.0 - 360.0
    p = np.interp(true, fine, fine_pressure, period=720.0)
    cycles = p[None] * (1.0 + 0.01 * rng.standard_normal((n_cycles, 1)))
    scale = {"bar": 1e-5, "Pa": 1.0}[unit]
    written = (
        cycles + offset_bar * 1e5 + noise_bar * 1e5 * rng.standard_normal(cycles.shape)
    ) * scale
    if layout == "wide":
        table = np.column_stack([angle, written.T])
    elif layout == "long":
        table = np.column_stack([np.tile(angle, n_cycles), written.ravel()])
    elif layout == "continuous":
        run = (angle[None] + 720.0 * np.arange(n_cycles)[:, None]).ravel()
        table = np.column_stack([run, written.ravel()])
    else:
        raise ValueError(f"layout {layout!r}: use long, wide or continuous")
    np.savetxt(os.fspath(path), table, delimiter="\t", fmt="%.6g")
    return {"angle_deg": angle, "pressure_pa": cycles}
