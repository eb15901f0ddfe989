"""How well a twin reproduces recordings: per-record scores, the `TwinFit` and its reports."""

import dataclasses
import json

import numpy as np

import jaxengine as je


SCORE_NAMES = ("pressure_rms_pct", "peak_angle_err_deg", "imep_err_pct", "ripple_rms_pct")
"""Per record: RMS pressure error over the cycle (% of the measured peak), |peak angle error|
(deg), |IMEP error| (% of the measured IMEP; NaN for motored records), RMS error of the speed
ripple, omega minus its cycle mean (% of the measured ripple's RMS)."""

EXTRA_SCORES = ("imep_err_bar",)
"""Scored beside `SCORE_NAMES` with no target: |IMEP error| in bar (NaN for motored records),
the absolute reading of a relative error on a small (no-load) IMEP."""

TARGETS = {
    "pressure_rms_pct": 5.0,
    "peak_angle_err_deg": 2.0,
    "imep_err_pct": 5.0,
    "ripple_rms_pct": 15.0,
}
"""The twin's targets on held-out recordings (issue 14)."""


def score_records(theta, p_sim, p_meas, rip_sim, rip_meas, volume, motored):
    """Scores [n] of simulated against measured mean cycles, a dict keyed by `SCORE_NAMES`
    and `EXTRA_SCORES` (and the IMEPs, Pa: `imep_sim_pa`, `imep_meas_pa`).

    `theta` [S] deg; `p_*` [n, S] Pa; `rip_*` [n, S] rad/s; `volume` [S] m^3 (the same for
    both, so the IMEP compares the pressures only); `motored` [n] bool.

    !!! example
        ```python
        import numpy as np
        from fit.twin import score_records
        th = np.arange(-360.0, 360.0, 1.0)
        v = 1e-4 * (1.1 - np.cos(np.deg2rad(th)))
        p = 1e5 + 30e5 * np.exp(-(((th - 10) / 20) ** 2))[None]
        r = np.sin(np.deg2rad(2 * th))[None]
        s = score_records(th, 1.02 * p, p, 0.9 * r, r, v, np.array([False]))
        round(float(s["ripple_rms_pct"][0]), 1)     # 10.0
        ```
    """
    p_sim, p_meas = np.atleast_2d(p_sim), np.atleast_2d(p_meas)
    ok = np.isfinite(p_meas)
    err = np.where(ok, p_sim - np.nan_to_num(p_meas), 0.0)
    peak = np.nanmax(p_meas, -1)
    rms_p = np.sqrt(np.sum(err**2, -1) / np.maximum(ok.sum(-1), 1)) / peak * 100
    _, a_sim = je.analysis.peak_pressure(p_sim, theta)
    _, a_meas = je.analysis.peak_pressure(np.nan_to_num(p_meas), theta)
    i_sim = np.asarray(je.analysis.imep(p_sim, volume))
    i_meas = np.asarray(je.analysis.imep(np.nan_to_num(p_meas), volume))
    imep_err = np.where(motored, np.nan, np.abs(i_sim - i_meas) / np.abs(i_meas) * 100)
    imep_bar = np.where(motored, np.nan, np.abs(i_sim - i_meas) / 1e5)
    rip_err = np.nan_to_num(np.atleast_2d(rip_sim) - np.atleast_2d(rip_meas))
    r_ref = np.sqrt(np.nanmean(np.atleast_2d(rip_meas) ** 2, -1))
    rms_r = np.sqrt(np.mean(rip_err**2, -1)) / r_ref * 100
    return {
        "pressure_rms_pct": rms_p,
        "peak_angle_err_deg": np.abs(np.asarray(a_sim) - np.asarray(a_meas)),
        "imep_err_pct": imep_err,
        "ripple_rms_pct": rms_r,
        "imep_err_bar": imep_bar,
        "imep_sim_pa": i_sim,
        "imep_meas_pa": i_meas,
    }


def _scored(scores):
    """The score names a dict holds: `SCORE_NAMES`, then those of `EXTRA_SCORES` it has."""
    return SCORE_NAMES + tuple(k for k in EXTRA_SCORES if k in scores)


def _median(scores, name, index=None):
    a = np.asarray(scores[name], float)
    a = a if index is None else a[np.asarray(index, int)]
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else float("nan")


@dataclasses.dataclass(frozen=True)
class TwinFit:
    """What `identify_engine` found.

    - `spec`: the fitted `EngineSpec` (write it with `je.save_spec` or `fit.twin.save_twin`).
    - `shared`, `shared_std`: {name: value, its 1-sigma (Gauss-Newton covariance scaled by the
      residual; optimistic when the model error is not white)} of `fit.twin.SHARED`, plus
      `total_inertia` (kg m^2, the train's inertias, the load rotor's and the conrod's shares)
      and `friction_constant` (Pa, Chen-Flynn A, from the run-downs).
    - `names` [n], `motored` [n], `holdout` (indices), `own` [n, 5] (`fit.twin.OWN`, held-out
      records: predicted from the operating data), `load_torque` [n] (N m, what holds each
      record's speed in the twin), `rundown_loss_torque` [n] (N m, measured J * deceleration;
      NaN where not a run-down).
    - `scores`, `baseline_scores`: dicts of [n] arrays (`fit.twin.SCORE_NAMES`) for the twin
      and for the spec guess driven by the same operating data with no fit.
    - `iterations`, `cost_history` (RMS residual per accepted step), `converged`, `message`,
      `at_bounds` (shared names on their bounds), `wall_s`.
    - `traces`: the mean cycles behind the scores, {"theta" [S] deg, "measured_pressure",
      "twin_pressure", "baseline_pressure" [n, S] Pa, "measured_ripple", "twin_ripple",
      "baseline_ripple" [n, S] rad/s} (for plots).

    !!! example
        ```python
        import numpy as np, jaxengine as je
        from fit.twin import SCORE_NAMES, TwinFit
        s = {k: np.array([1.0, 2.0]) for k in SCORE_NAMES}
        tw = TwinFit(spec=je.presets.get("genset-196"), shared={}, shared_std={},
                     names=("a", "b"), motored=np.zeros(2, bool), holdout=(1,),
                     own=np.ones((2, 5)), load_torque=np.ones(2),
                     rundown_loss_torque=np.full(2, np.nan), scores=s, baseline_scores=s,
                     iterations=1, cost_history=(1.0, 0.1), converged=True, message="",
                     at_bounds=(), wall_s=0.0)
        tw.medians("holdout")["pressure_rms_pct"]      # 2.0
        ```
    """

    spec: object
    shared: dict
    shared_std: dict
    names: tuple
    motored: np.ndarray
    holdout: tuple
    own: np.ndarray
    load_torque: np.ndarray
    rundown_loss_torque: np.ndarray
    scores: dict
    baseline_scores: dict
    iterations: int
    cost_history: tuple
    converged: bool
    message: str
    at_bounds: tuple
    wall_s: float
    traces: dict = dataclasses.field(default_factory=dict)

    def medians(self, which="holdout", baseline=False):
        """Median of each score over the held-out ("holdout") or fitted ("train") records."""
        n = len(self.names)
        idx = self.holdout if which == "holdout" else [i for i in range(n) if i not in self.holdout]
        s = self.baseline_scores if baseline else self.scores
        return {k: _median(s, k, idx) for k in _scored(s)}

    def summary(self) -> str:
        """A few lines for logs and the CLI."""
        sh = ", ".join(
            f"{k} {self.shared[k]:.4g} +- {self.shared_std.get(k, float('nan')):.2g}"
            for k in self.shared
        )
        lines = [
            f"twin from {len(self.names) - len(self.holdout)} records "
            f"({'converged' if self.converged else 'NOT converged'}: {self.message}; "
            f"{self.iterations} steps, RMS residual {self.cost_history[0]:.4g} -> "
            f"{self.cost_history[-1]:.4g}, {self.wall_s:.0f} s)",
            sh,
        ]
        for which in ("train", "holdout"):
            if which == "holdout" and not self.holdout:
                continue
            t, b = self.medians(which), self.medians(which, baseline=True)
            lines.append(
                f"{which} medians (twin / baseline; target): "
                + "; ".join(
                    f"{k} {t[k]:.3g} / {b.get(k, float('nan')):.3g} ({TARGETS.get(k, '-')})"
                    for k in t
                )
            )
        if self.at_bounds:
            lines.append("at bounds: " + ", ".join(self.at_bounds))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """Everything but the spec, as plain JSON types (NaN as null)."""
        plain = lambda a: [None if not np.isfinite(x) else float(x) for x in np.ravel(a)]
        return {
            "shared": {k: float(v) for k, v in self.shared.items()},
            "shared_std": {k: float(v) for k, v in self.shared_std.items()},
            "records": [
                {
                    "name": self.names[i],
                    "motored": bool(self.motored[i]),
                    "held_out": i in self.holdout,
                    "own": dict(
                        zip(
                            ("intake_pressure_bar", "start_deg", "duration_deg", "m", "energy_j"),
                            plain(self.own[i]),
                        )
                    ),
                    "load_torque_nm": plain(self.load_torque[i : i + 1])[0],
                    "rundown_loss_torque_nm": plain(self.rundown_loss_torque[i : i + 1])[0],
                    "scores": {
                        k: plain(self.scores[k][i : i + 1])[0] for k in _scored(self.scores)
                    },
                    "baseline": {
                        k: plain(self.baseline_scores[k][i : i + 1])[0]
                        for k in _scored(self.baseline_scores)
                    },
                }
                for i in range(len(self.names))
            ],
            "medians": {
                w: {"twin": self.medians(w), "baseline": self.medians(w, baseline=True)}
                for w in ("train", "holdout")
            },
            "targets": TARGETS,
            "iterations": self.iterations,
            "cost_history": [float(c) for c in self.cost_history],
            "converged": self.converged,
            "message": self.message,
            "at_bounds": list(self.at_bounds),
            "wall_s": self.wall_s,
        }

    def to_json(self) -> str:
        """`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), indent=1)

    def to_markdown(self) -> str:
        """A short report: the identified values and the score table."""
        out = ["# Engine twin", "", "| parameter | value | 1-sigma |", "|---|---|---|"]
        out += [
            f"| {k} | {v:.5g} | {self.shared_std.get(k, float('nan')):.2g} |"
            for k, v in self.shared.items()
        ]
        out += ["", "| records | score | twin | baseline | target |", "|---|---|---|---|---|"]
        for which in ("train", "holdout") if self.holdout else ("train",):
            t, b = self.medians(which), self.medians(which, baseline=True)
            out += [
                f"| {which} | {k} | {t[k]:.3g} | {b.get(k, float('nan')):.3g} | "
                f"{TARGETS.get(k, '-')} |"
                for k in t
            ]
        out += ["", self.summary().splitlines()[0]]
        return "\n".join(out) + "\n"
