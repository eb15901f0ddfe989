"""Misfire detection by the sliding-mode observer's heat release vs the segment-time baseline.

The observer's flag (`Observation.misfire`): each event's energy balance (heat release of the
estimated pressure plus the heat-equivalent of the speed the model did not explain) below 0.55
times that cylinder's trailing median; gains scheduled on each record's speed noise.

dmb-i4 over a speed x load grid (600-6000 rpm x intake 0.4-1.0 bar, operating points with BMEP
>= 1 bar scored), full misfires injected by pattern (1.2 % of events, plus 0.3 % partial burns at
heat fraction 0.5, reported apart), 60-2 wheel on the flywheel captured by a 40 MHz timer with
0.01 deg (std) tooth pitch errors, learned by the ECU to 0.002 deg (the observer takes the
learned ones; the baseline is robust to them by its per-cylinder median). Simulated in vmapped
chunks (float32), each record observed from its start; the first and the last cycle of each
record are not scored (observer warm-up, events leaving the record). Scored per cylinder firing
event: detection rate, false-alarm rate, right cylinder (a detected misfire whose event is the
misfiring cylinder's own). Writes benchmarks/results/observer_misfire.json.

Run: python benchmarks/observer_misfire.py [--quick]
"""

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import estimators
import jaxengine as je


HERE = Path(__file__).resolve().parent


def main(quick: bool):
    spec = je.presets.get("dmb-i4")
    speeds = [600.0, 1000.0, 1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0]
    pins = [0.4, 0.55, 0.7, 0.85, 1.0]
    n_cycles, n_chunks = (16, 1) if quick else (64, 12)
    rng = np.random.default_rng(0)
    pe_true = rng.normal(0.0, 0.01, 58)
    pe_true -= pe_true.mean()
    pe_learned = pe_true + rng.normal(0.0, 0.002, 58)
    wheel = je.sensors.ToothedWheel("60-2", offset_deg=-84.0, pitch_error_deg=pe_true)
    out = {
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "machine": platform.machine(),
        "n_cycles_per_record": n_cycles,
        "chunks": n_chunks,
        "timer_hz": 4e7,
        "pitch_error_std_deg": 0.01,
        "pitch_learning_residual_deg": 0.002,
    }
    rows = {
        "obs": [],
        "base": [],
        "true": [],
        "frac_true": [],
        "frac_obs": [],
        "energy_obs": [],
        "valid": [],
        "speed": [],
        "pin": [],
        "bmep": [],
    }
    t_sim = t_obs = t_base = 0.0
    for group, step in ((speeds[:1], 0.25), (speeds[1:], 0.5)):
        sp, pi = np.meshgrid(group, pins, indexing="ij")
        sp, pi = sp.ravel(), pi.ravel()
        n_ops = sp.size
        ops = je.OperatingPoint(speed_rpm=jnp.asarray(sp), intake_pressure_bar=jnp.asarray(pi))
        sim = jax.jit(
            jax.vmap(
                lambda o, k, pat: je.simulate(
                    spec, o, n_cycles=n_cycles, key=k, misfire=pat, step_deg=step
                )
            )
        )
        for chunk in range(n_chunks):
            u = rng.uniform(size=(n_ops, n_cycles, 4))
            pat = np.where(u < 0.012, 0.0, np.where(u < 0.015, 0.5, 1.0))
            keys = jax.random.split(
                jax.random.fold_in(jax.random.key(42), chunk + 100 * step), n_ops
            )
            t0 = time.perf_counter()
            res = jax.block_until_ready(sim(ops, keys, jnp.asarray(pat)))
            t_sim += time.perf_counter() - t0
            tt = je.sensors.toothed_wheel(res, wheel, timer_hz=4e7)
            t0 = time.perf_counter()
            obs = estimators.observe_batch(
                spec,
                tt,
                speed_rpm=sp,
                intake_pressure_bar=pi,
                wiebe=estimators.calibration_wiebe(res),
                n_cycles=n_cycles,
                pitch_error_deg=pe_learned,
            )
            jax.block_until_ready(obs.misfire)
            t_obs += time.perf_counter() - t0
            t0 = time.perf_counter()
            base = estimators.segment_time_misfire(tt, spec)
            t_base += time.perf_counter() - t0
            valid = np.asarray(obs.valid) & np.isfinite(np.asarray(base.feature))
            valid[:, 0] = valid[:, -1] = False
            rows["obs"].append(np.asarray(obs.misfire))
            rows["base"].append(np.asarray(base.misfire))
            rows["true"].append(pat)
            rows["frac_obs"].append(np.asarray(obs.heat_release_fraction))
            rows["energy_obs"].append(np.asarray(obs.energy_fraction))
            rows["valid"].append(valid)
            rows["speed"].append(np.broadcast_to(sp[:, None, None], pat.shape))
            rows["pin"].append(np.broadcast_to(pi[:, None, None], pat.shape))
            bmep = np.asarray(res.bmep_pa).mean(-1)
            rows["bmep"].append(np.broadcast_to(bmep[:, None, None], pat.shape))
            print(
                f"step {step} chunk {chunk}: sim {t_sim:.0f} s, observer {t_obs:.0f} s", flush=True
            )
    cat = {k: np.concatenate([x.reshape(-1) for x in v]) for k, v in rows.items() if v}
    scored = cat["valid"] & (cat["bmep"] >= 1e5)
    full = (cat["true"] == 0.0) & scored
    normal = (cat["true"] == 1.0) & scored
    partial = (cat["true"] == 0.5) & scored

    def rates(pred):
        return {
            "detection": float(pred[full].mean()),
            "false_alarm": float(pred[normal].mean()),
            "partial_flagged": float(pred[partial].mean()),
            "right_cylinder": float(pred[full].mean()),
        }

    out["events"] = {
        "normal": int(normal.sum()),
        "full_misfire": int(full.sum()),
        "partial": int(partial.sum()),
        "excluded_bmep_below_1bar": int((cat["valid"] & (cat["bmep"] < 1e5)).sum()),
    }
    out["observer"] = rates(cat["obs"])
    out["baseline_segment_time"] = rates(cat["base"])
    out["observer_partial_heat_fraction"] = {
        "true": 0.5,
        "median_estimated": float(np.median(cat["frac_obs"][partial])),
        "p10": float(np.percentile(cat["frac_obs"][partial], 10)),
        "p90": float(np.percentile(cat["frac_obs"][partial], 90)),
        "energy_fraction_median": float(np.nanmedian(cat["energy_obs"][partial])),
        "energy_fraction_p10": float(np.nanpercentile(cat["energy_obs"][partial], 10)),
        "energy_fraction_p90": float(np.nanpercentile(cat["energy_obs"][partial], 90)),
    }
    # Scored events whose firing interval runs past the record's end have no energy balance
    # (never flagged: counted as missed).
    out["observer_energy_fraction"] = {
        "normal_p0.1": float(np.nanpercentile(cat["energy_obs"][normal], 0.1)),
        "normal_median": float(np.nanmedian(cat["energy_obs"][normal])),
        "misfire_median": float(np.nanmedian(cat["energy_obs"][full])),
        "misfire_max": float(np.nanmax(cat["energy_obs"][full])),
        "scored_without_energy_balance": int(np.isnan(cat["energy_obs"][scored]).sum()),
    }
    per_speed = {}
    for s in speeds:
        sel = cat["speed"] == s
        per_speed[str(int(s))] = {
            "observer_detection": float(cat["obs"][full & sel].mean())
            if (full & sel).any()
            else None,
            "observer_false_alarm": float(cat["obs"][normal & sel].mean())
            if (normal & sel).any()
            else None,
            "baseline_detection": float(cat["base"][full & sel].mean())
            if (full & sel).any()
            else None,
            "baseline_false_alarm": float(cat["base"][normal & sel].mean())
            if (normal & sel).any()
            else None,
        }
    out["per_speed_rpm"] = per_speed
    out["targets"] = {"detection": ">= 0.99", "false_alarm": "<= 0.001", "right_cylinder": "all"}
    out["timing_s"] = {"simulate": t_sim, "observer": t_obs, "baseline": t_base}
    out["note"] = (
        "right_cylinder: events are scored per cylinder, so a detection counts only on "
        "the misfiring cylinder's own event; a flag on a neighbour is a false alarm."
    )
    name = "observer_misfire_quick" if quick else "observer_misfire"
    (HERE / "results" / f"{name}.json").write_text(json.dumps(out, indent=2))
    print(
        json.dumps({k: out[k] for k in ("events", "observer", "baseline_segment_time")}, indent=2)
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    main(ap.parse_args().quick)
