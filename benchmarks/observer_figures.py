"""The paper's figures in kind (paper 000, figs. of section 3-4), from the observer on si-1cyl.

1. true vs estimated crank speed at high and at low load;
2. true vs estimated cylinder pressure at high and at low load (on line and refined offline);
3. the relative pressure error over the cycle (the window W shaded), on line and offline;
4. the estimated heat release of a normal and of a misfiring cycle (and the true heat), with
   each event's energy balance (the misfire score) in the title.
Operating points 3600 rpm (the paper's high-load speed) at 0.95 bar and 0.4 bar intake; cycle 4
misfires. Writes benchmarks/results/observer_fig_{speed,pressure,error,heat_release}.png.

Run: python benchmarks/observer_figures.py
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib


matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import estimators
import jaxengine as je


HERE = Path(__file__).resolve().parent


def main():
    spec = je.presets.get("si-1cyl")
    n = 8
    pattern = jnp.ones((n, 1)).at[4, 0].set(0.0)
    sp, pi = np.array([3600.0, 3600.0]), np.array([0.95, 0.4])
    ops = je.OperatingPoint(speed_rpm=jnp.asarray(sp), intake_pressure_bar=jnp.asarray(pi))
    keys = jax.random.split(jax.random.key(31), 2)
    res = jax.vmap(lambda o, k: je.simulate(spec, o, n_cycles=n, key=k, misfire=pattern))(ops, keys)
    tt = je.sensors.toothed_wheel(
        res, je.sensors.ToothedWheel("60-2", offset_deg=-84.0), timer_hz=4e7
    )
    obs = estimators.observe_batch(
        spec,
        tt,
        speed_rpm=sp,
        intake_pressure_bar=pi,
        wiebe=estimators.calibration_wiebe(res),
        n_cycles=n,
        offline=True,
    )
    grid = np.asarray(obs.crank_angle_deg)[0]
    labels = ("high load (0.95 bar)", "low load (0.4 bar)")
    k = 2  # a normal cycle
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i in range(2):
        ax[i].plot(grid, np.asarray(res.omega[i, k]) * 30 / np.pi, label="true")
        ax[i].plot(grid, np.asarray(obs.omega[i, k]) * 30 / np.pi, "--", label="offline")
        ax[i].set_ylabel("speed (rpm)")
        ax[i].set_title(labels[i])
        ax[i].legend()
    ax[1].set_xlabel("crank angle (deg)")
    fig.tight_layout()
    fig.savefig(HERE / "results" / "observer_fig_speed.png", dpi=110)
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i in range(2):
        ax[i].plot(grid, np.asarray(res.pressure[i, k, 0]) / 1e5, label="true")
        ax[i].plot(grid, np.asarray(obs.pressure_online[i, k, 0]) / 1e5, ":", label="on line")
        ax[i].plot(grid, np.asarray(obs.pressure[i, k, 0]) / 1e5, "--", label="offline")
        ax[i].set_ylabel("pressure (bar)")
        ax[i].set_title(labels[i])
        ax[i].set_xlim(-180, 180)
        ax[i].legend()
    ax[1].set_xlabel("crank angle (deg)")
    fig.tight_layout()
    fig.savefig(HERE / "results" / "observer_fig_pressure.png", dpi=110)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i in range(2):
        e = (
            np.asarray(obs.pressure[i, 1:4, 0]) - np.asarray(res.pressure[i, 1:4, 0])
        ) / np.asarray(res.pressure[i, 1:4, 0])
        ax.plot(grid, 100 * e.T, color=f"C{i}", lw=0.8, label=[labels[i] + " offline", None, None])
        e_on = (
            np.asarray(obs.pressure_online[i, 1:4, 0]) - np.asarray(res.pressure[i, 1:4, 0])
        ) / np.asarray(res.pressure[i, 1:4, 0])
        ax.plot(grid, 100 * e_on.T, ":", color=f"C{i}", lw=0.8, label=["on line", None, None])
    for a, b in ((-130, -20), (20, 130)):
        ax.axvspan(a, b, color="0.9", zorder=0)
    ax.set_xlim(-180, 180)
    ax.set_ylim(-30, 30)
    ax.set_xlabel("crank angle (deg)")
    ax.set_ylabel("(p_hat - p) / p (%)")
    ax.set_title("pressure error over the cycle (window W shaded), 3 cycles each")
    ax.legend()
    fig.tight_layout()
    fig.savefig(HERE / "results" / "observer_fig_error.png", dpi=110)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    q = np.asarray(obs.heat_release[0, :, 0])
    ax.plot(grid, q[k], label=f"estimated, normal cycle {k}")
    ax.plot(grid, q[4], label="estimated, misfire cycle 4")
    e_exp = float(np.asarray(res.wiebe.energy_j[0, k, 0]))
    ax.plot(grid, e_exp * np.asarray(res.mfb[0, k, 0]), ":", label="true heat (normal)")
    ax.set_xlim(-140, 140)
    ax.set_xlabel("crank angle (deg)")
    ax.set_ylabel("heat release (J)")
    ef = np.asarray(obs.energy_fraction[0, :, 0])
    ax.set_title(
        f"estimated heat release, high load (energy balance: normal {ef[k]:.2f}, "
        f"misfire {ef[4]:.2f})"
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(HERE / "results" / "observer_fig_heat_release.png", dpi=110)
    print("heat fractions", np.round(np.asarray(obs.heat_release_fraction[:, :, 0]), 2))
    print("energy fractions", np.round(np.asarray(obs.energy_fraction[:, :, 0]), 2))
    print("misfire flags", np.asarray(obs.misfire[:, :, 0]).astype(int))


if __name__ == "__main__":
    main()
