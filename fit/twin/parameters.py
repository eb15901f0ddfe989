"""The twin's unknowns: engine-wide (shared) and per-record, their bounds and their scaling.

Every unknown is fitted as an unconstrained z with value = centre + half_width * tanh(z)
inside its bounds (a smooth box, as in `fit.identify`), so Levenberg-Marquardt never leaves the
admissible range and a parameter on its bound shows as |tanh z| -> 1.
"""

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np


SHARED = ("inertia_scale", "compression_ratio", "conrod", "heat_transfer_scale")
"""Engine-wide unknowns: a factor on every inertia of the train (flywheel, generator rotor),
the compression ratio (-), the conrod length (m), the Woschni multiplier (-)."""

OWN = ("intake_pressure_bar", "start_deg", "duration_deg", "m", "energy_j")
"""Per-record unknowns: the intake pressure that sets the trapped mass (bar abs), the record's
Wiebe law (start deg after firing TDC, duration deg, form factor m, heat released J)."""


@dataclasses.dataclass(frozen=True)
class TwinBounds:
    """Admissible ranges of the unknowns; shared ones relative to the spec guess.

    - `inertia_scale`, `heat_transfer_scale`: (lo, hi) factors;
    - `compression_ratio`, `conrod`: (lo, hi) factors on the guess's value;
    - `intake_pressure_bar` (bar abs), `start_deg`, `duration_deg` (deg), `m` (-): (lo, hi);
    - `energy_factor`: (lo, hi) factors on each record's first energy estimate (J);
    - `tdc_shift_deg`: (lo, hi) deg, the shift of each mounting's TDC (`fit.twin.tdc`).

    !!! example
        ```python
        from fit.twin import TwinBounds
        b = TwinBounds(compression_ratio=(0.9, 1.1))   # CR within 10 % of the guess
        ```
    """

    inertia_scale: tuple[float, float] = (0.1, 10.0)
    compression_ratio: tuple[float, float] = (0.8, 1.2)
    conrod: tuple[float, float] = (0.85, 1.2)
    heat_transfer_scale: tuple[float, float] = (0.3, 3.0)
    intake_pressure_bar: tuple[float, float] = (0.15, 1.6)
    start_deg: tuple[float, float] = (-70.0, 15.0)
    duration_deg: tuple[float, float] = (10.0, 180.0)
    m: tuple[float, float] = (0.2, 6.0)
    energy_factor: tuple[float, float] = (0.2, 5.0)
    tdc_shift_deg: tuple[float, float] = (-8.0, 8.0)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            lo, hi = getattr(self, f.name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ValueError(
                    f"TwinBounds.{f.name}=({lo}, {hi}): give finite bounds with lo < hi."
                )
            if f.name not in ("start_deg", "tdc_shift_deg") and lo <= 0:
                raise ValueError(f"TwinBounds.{f.name}: the lower bound must be > 0, got {lo}.")

    def shared_box(self, spec, n_shift=0):
        """(lo [4 + n_shift], hi [4 + n_shift]) of the shared unknowns in physical units, for
        this guess: `SHARED`, then `n_shift` TDC shifts (deg)."""
        g = spec.geometry
        cr, rod = float(g.compression_ratio), float(g.conrod)
        lo = [self.inertia_scale[0], cr * self.compression_ratio[0], rod * self.conrod[0]]
        hi = [self.inertia_scale[1], cr * self.compression_ratio[1], rod * self.conrod[1]]
        # a compression ratio must stay above 1 whatever the factors
        lo[1] = max(lo[1], 1.5)
        return (
            np.array(lo + [self.heat_transfer_scale[0]] + [self.tdc_shift_deg[0]] * n_shift),
            np.array(hi + [self.heat_transfer_scale[1]] + [self.tdc_shift_deg[1]] * n_shift),
        )

    def own_box(self, energy0):
        """(lo [n, 5], hi [n, 5]) of each record's unknowns; `energy0` [n] first estimates (J)."""
        e = np.maximum(np.asarray(energy0, float), 1.0)
        n = e.shape[0]
        fixed = [self.intake_pressure_bar, self.start_deg, self.duration_deg, self.m]
        lo = np.stack([np.full(n, b[0]) for b in fixed] + [e * self.energy_factor[0]], -1)
        hi = np.stack([np.full(n, b[1]) for b in fixed] + [e * self.energy_factor[1]], -1)
        return lo, hi


def to_value(z, lo, hi):
    """Bounded value of the unconstrained z (any shape, broadcast with lo, hi)."""
    return 0.5 * (lo + hi) + 0.5 * (hi - lo) * jnp.tanh(z)


def to_z(value, lo, hi):
    """Inverse of `to_value`, with the value clipped just inside its box."""
    u = (2.0 * np.asarray(value, float) - (lo + hi)) / (hi - lo)
    return np.arctanh(np.clip(u, -0.98, 0.98))


def value_slope(z, lo, hi):
    """d value / d z (for the uncertainties in physical units)."""
    return 0.5 * (hi - lo) * (1.0 - np.tanh(np.asarray(z)) ** 2)


def apply_shared(spec, shared):
    """The spec with the shared unknowns [4] (values, not z; TDC shifts after them ignored)
    put in.

    The inertia factor multiplies every mass of the crank train and the load's (generator or
    dynamometer rotor) inertia: the fired speed ripple and a run-down see their sum.

    !!! example
        ```python
        import jax.numpy as jnp, jaxengine as je
        from fit.twin import apply_shared
        spec = je.presets.get("si-1cyl")
        s2 = apply_shared(spec, jnp.array([2.0, 9.0, 0.14, 1.2]))
        float(s2.geometry.compression_ratio)     # 9.0
        ```
    """
    return eqx.tree_at(
        lambda s: (
            s.crank.inertia,
            s.dynamometer.inertia,
            s.geometry.compression_ratio,
            s.geometry.conrod,
            s.heat_transfer.scale,
        ),
        spec,
        (
            spec.crank.inertia * shared[0],
            spec.dynamometer.inertia * shared[0],
            shared[1],
            shared[2],
            spec.heat_transfer.scale * shared[3],
        ),
    )


def shared_guess(spec, n_shift=0):
    """The guess's shared values [4 + n_shift]: factor 1, its CR and conrod, factor 1, then
    no TDC shift (0 deg) per mounting."""
    g = spec.geometry
    return np.array([1.0, float(g.compression_ratio), float(g.conrod), 1.0] + [0.0] * n_shift)
