"""The closed spark loop: tracking, the integrator's rules, gradients, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxengine as je
from jaxengine.control import MFB50PI, Observation, OpenLoopMap, SparkMap


SPEC = je.presets.get("dmb-i4")
OP = je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.6)
# A map 6 deg too retarded for this engine (its MFB50 lands near 14 deg, not 8).
MAP = SparkMap(jnp.array([2000.0]), jnp.array([0.4, 1.0]), jnp.array([[26.0, 18.0]]))


@pytest.fixture(scope="module")
def loops():
    pi = MFB50PI(MAP, kp=0.0, ki=0.3, target_mfb50_deg=8.0)
    run = lambda ctrl, obs: je.simulate_closed_loop(
        SPEC, OP, ctrl, n_cycles=40, key=jax.random.key(3), observe=obs
    )
    return {
        "open": run(OpenLoopMap(MAP), je.control.ideal_sensor(SPEC)),
        "ideal": run(pi, je.control.ideal_sensor(SPEC)),
        "pressure": run(pi, je.control.pressure_sensor(SPEC)),
    }


def test_the_loop_pulls_mfb50_to_its_target_and_the_open_loop_does_not(loops):
    late = lambda r: np.nanmean(np.asarray(r.mfb50_true)[-15:], axis=0)  # per cylinder
    assert np.all(np.abs(late(loops["ideal"]) - 8.0) < 1.5), late(loops["ideal"])
    assert np.all(late(loops["open"]) - 8.0 > 3.0), late(loops["open"])
    assert int(loops["ideal"].result) == 0
    # the map's spark stays; the loop advances it
    spark = np.asarray(loops["ideal"].spark_advance_deg)
    assert np.all(spark[-1] > spark[0] + 3.0)


def test_each_estimate_is_of_its_own_event(loops):
    ideal = loops["ideal"]
    np.testing.assert_allclose(ideal.mfb50_est, ideal.mfb50_true, atol=1e-9)
    # R&W on the simulated pressure: within a few degrees of the true burn, every cycle
    err = np.asarray(loops["pressure"].mfb50_est - loops["pressure"].mfb50_true)
    assert np.all(np.isfinite(err)) and np.all(np.abs(err) < 4.0), np.abs(err).max()


def _obs(mfb50, valid):
    n = len(mfb50)
    lag = jnp.zeros(n, jnp.int32)
    return Observation(jnp.asarray(mfb50), jnp.asarray(valid), jnp.zeros(n), 2000.0, 0.6, lag)


def test_invalid_cycles_and_a_saturated_spark_do_not_wind_the_integrator():
    pi = MFB50PI(MAP, kp=0.0, ki=0.5, target_mfb50_deg=8.0, spark_max_deg=23.0)
    spark, state = pi.init(OP, 2)
    # cylinder 0 is late but flagged invalid; cylinder 1 is late and the spark would pass 23
    for _ in range(5):
        spark, state = pi.step(_obs([20.0, 20.0], [False, True]), state)
    assert float(state.integral[0]) == 0.0
    assert float(spark[1]) == 23.0
    assert float(state.integral[1]) < 23.0 - 22.0 + 0.5 * 12.0 + 1e-9  # stopped at the limit


def test_averaging_holds_the_last_cycles():
    pi = MFB50PI(MAP, kp=1.0, ki=0.0, target_mfb50_deg=8.0, average_cycles=4)
    spark, state = pi.init(OP, 1)
    ff = float(MAP(2000.0, 0.6))
    for x in (12.0, 8.0, 8.0, 8.0):
        spark, state = pi.step(_obs([x], [True]), state)
    assert float(spark[0]) == pytest.approx(ff + 1.0)  # mean of the last four, minus target
    spark, state = pi.step(_obs([8.0], [True]), state)
    assert float(spark[0]) == pytest.approx(ff)


def test_gradient_through_the_loop_matches_finite_differences():
    spec = je.presets.get("si-1cyl")
    op = je.OperatingPoint(speed_rpm=2000.0, intake_pressure_bar=0.6)
    smap = SparkMap(jnp.array([2000.0]), jnp.array([0.6]), jnp.array([[20.0]]))

    def loss(ki):
        pi = MFB50PI(smap, kp=0.05, ki=ki, target_mfb50_deg=8.0)
        r = je.simulate_closed_loop(spec, op, pi, n_cycles=8, key=jax.random.key(0))
        return jnp.mean((r.mfb50_true - 8.0) ** 2)

    g = jax.grad(loss)(0.3)
    h = 1e-4
    fd = (loss(0.3 + h) - loss(0.3 - h)) / (2 * h)
    assert float(g) == pytest.approx(float(fd), rel=1e-4)
    assert abs(float(g)) > 1e-3


def test_bad_controllers_are_refused_before_compiling():
    class NoStep:
        def init(self, op, n_cyl):
            return jnp.zeros(n_cyl), ()

    with pytest.raises(TypeError, match="step"):
        je.simulate_closed_loop(SPEC, OP, NoStep(), n_cycles=2, key=jax.random.key(0))

    class WrongShape(OpenLoopMap):
        def init(self, op, n_cyl):
            return jnp.zeros(n_cyl + 1), ()

    with pytest.raises(ValueError, match=r"\[n_cylinders\]"):
        je.simulate_closed_loop(SPEC, OP, WrongShape(MAP), n_cycles=2, key=jax.random.key(0))

    class WrongStep(OpenLoopMap):
        def step(self, obs, state):
            return jnp.zeros(2, jnp.int32), state

    with pytest.raises(ValueError, match=r"WrongStep.step gives spark"):
        je.simulate_closed_loop(SPEC, OP, WrongStep(MAP), n_cycles=2, key=jax.random.key(0))
    with pytest.raises(ValueError, match="burn_rate_factor has shape"):
        je.simulate_closed_loop(
            SPEC,
            OP,
            OpenLoopMap(MAP),
            n_cycles=2,
            key=jax.random.key(0),
            burn_rate_factor=[1, 2, 3],
        )
    import estimators

    sensor = estimators.loop_mfb50_sensor(je.presets.get("si-1cyl"))
    with pytest.raises(ValueError, match="built for firing angles"):
        je.simulate_closed_loop(
            SPEC, OP, OpenLoopMap(MAP), n_cycles=2, key=jax.random.key(0), observe=sensor
        )
    with pytest.raises(ValueError, match="spark-ignition"):
        je.simulate_closed_loop(
            je.presets.get("changfa-186f"),
            OP,
            OpenLoopMap(MAP),
            n_cycles=2,
            key=jax.random.key(0),
        )


def test_mbt_seeking_climbs_to_the_best_spark_of_a_known_plant():
    # work peaks at 30 deg of spark; the map says 20 deg
    smap = SparkMap(jnp.array([2000.0]), jnp.array([0.6]), jnp.array([[20.0]]))
    es = je.control.MBTSeeking(smap)
    spark, state = es.init(OP, 1)
    step = jax.jit(lambda o, s: es.step(o, s))
    sparks = []
    for _ in range(300):
        work = 1000.0 - (spark - 30.0) ** 2
        obs = Observation(
            jnp.zeros(1), jnp.ones(1, bool), work, 2000.0, 0.6, jnp.zeros(1, jnp.int32)
        )
        spark, state = step(obs, state)
        sparks.append(float(spark[0]))
    assert np.mean(sparks[:4]) < 23.0
    assert abs(np.mean(sparks[-40:]) - 30.0) < 1.0, np.mean(sparks[-40:])
