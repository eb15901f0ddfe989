"""fit.training.gradient_mode: forward- and reverse-mode gradients agree, and the fits that take
`gradient=` give the same answer either way (float64, tiny cases)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import fit
import jaxengine as je
from fit.training.gradient_mode import (
    FORWARD_MAX_PARAMS,
    choose_mode,
    forward_gradient,
    parameter_count,
    value_and_grad,
)


jax.config.update("jax_enable_x64", True)


def _loss(p, x):
    return jnp.sum(jnp.sin(p["a"] * x) ** 2) + jnp.exp(p["b"][0]) * jnp.sum(p["b"] * x[:2])


def _params():
    return {"a": jnp.array(0.7), "b": jnp.array([0.3, -1.2]), "n": 3}


def _close(a, b, rtol=1e-12):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=0.0)


@pytest.mark.parametrize("mode", ["forward", "reverse", "auto"])
def test_value_and_grad_matches_jax(mode):
    x = jnp.linspace(-1.0, 2.0, 5)
    value, grad = value_and_grad(_loss, mode)(_params(), x)
    diff = {"a": jnp.array(0.7), "b": jnp.array([0.3, -1.2])}
    ref_value, ref_grad = jax.value_and_grad(lambda d: _loss({**d, "n": 3}, x))(diff)
    _close(value, ref_value)
    _close(grad["a"], ref_grad["a"])
    _close(grad["b"], ref_grad["b"])
    assert grad["n"] is None


def test_value_and_grad_under_jit():
    x = jnp.linspace(-1.0, 2.0, 5)
    fwd = jax.jit(lambda p: value_and_grad(_loss, "forward")({**p, "n": 3}, x))
    rev = jax.jit(lambda p: value_and_grad(_loss, "reverse")({**p, "n": 3}, x))
    diff = {"a": jnp.array(0.7), "b": jnp.array([0.3, -1.2])}
    (v1, g1), (v2, g2) = fwd(diff), rev(diff)
    _close(v1, v2)
    _close(g1["b"], g2["b"])


def test_forward_gradient_answers_reverse_mode():
    x = jnp.linspace(-1.0, 2.0, 5)
    diff = {"a": jnp.array(0.7), "b": jnp.array([0.3, -1.2])}
    wrapped = forward_gradient(lambda p, xx: _loss({**p, "n": 3}, xx))
    v1, g1 = jax.value_and_grad(wrapped)(diff, x)
    v2, g2 = jax.value_and_grad(lambda p: _loss({**p, "n": 3}, x))(diff)
    _close(v1, v2)
    _close(g1["a"], g2["a"])
    _close(g1["b"], g2["b"])
    # a cotangent other than 1 scales the gradient (the chain rule through an outer function)
    g3 = jax.grad(lambda p: 3.0 * wrapped(p, x))(diff)
    _close(g3["b"], 3.0 * g2["b"])


def test_choose_mode_and_count():
    assert parameter_count(_params()) == 3
    assert choose_mode("auto", FORWARD_MAX_PARAMS) == "forward"
    assert choose_mode("auto", FORWARD_MAX_PARAMS + 1) == "reverse"
    assert choose_mode("forward", 1000) == "forward"
    with pytest.raises(ValueError, match="gradient must be one of"):
        choose_mode("backward", 3)
    with pytest.raises(ValueError, match="gradient must be one of"):
        value_and_grad(_loss, "jvp")


def test_value_and_grad_rejects_non_scalar_forward():
    with pytest.raises(ValueError, match="must be a scalar"):
        value_and_grad(lambda p: p * 2.0, "forward")(jnp.ones(3))


@pytest.fixture(scope="module")
def one_cyl():
    spec = je.presets.get("si-1cyl")
    op = je.OperatingPoint(speed_rpm=2000.0)
    meas = je.simulate(spec, op, n_cycles=1, key=jax.random.key(0)).pressure
    return spec, op, meas


def _simulate_loss(spec, op, meas):
    def loss(p):
        s = eqx.tree_at(
            lambda t: (t.heat_transfer.scale, t.valves.intake_discharge),
            spec,
            (p[0], p[1]),
        )
        r = (je.simulate(s, op, n_cycles=1, key=jax.random.key(0)).pressure - meas) / 1e5
        return jnp.mean(r**2)

    return loss


@pytest.mark.slow  # two gradients through je.simulate; the identify test below runs both modes fast
def test_simulate_gradient_forward_matches_reverse(one_cyl):
    spec, op, meas = one_cyl
    loss = _simulate_loss(spec, op, meas)
    p0 = (spec.heat_transfer.scale, spec.valves.intake_discharge)
    p = jnp.array([1.2 * float(p0[0]), 0.9 * float(p0[1])])
    v1, g1 = jax.jit(value_and_grad(loss, "forward"))(p)
    v2, g2 = jax.jit(value_and_grad(loss, "reverse"))(p)
    _close(v1, v2, rtol=1e-10)
    assert float(jnp.max(jnp.abs(g2))) > 0
    np.testing.assert_allclose(np.asarray(g1), np.asarray(g2), rtol=1e-7)


def test_identify_scalar_loss_same_fit_either_mode(one_cyl):
    spec, op, meas = one_cyl
    start = eqx.tree_at(lambda s: s.heat_transfer.scale, spec, 1.3 * spec.heat_transfer.scale)

    def loss(s):
        r = (je.simulate(s, op, n_cycles=1, key=jax.random.key(0)).pressure - meas) / 1e5
        return jnp.mean(r**2)

    out = {}
    for mode in ("forward", "reverse"):
        _, rep = fit.identify(
            start, loss, select=lambda s: (s.heat_transfer.scale,), gradient=mode, max_steps=20
        )
        out[mode] = rep
    assert out["forward"].gradient == "forward" and out["reverse"].gradient == "reverse"
    truth = float(spec.heat_transfer.scale)
    fwd, rev = float(out["forward"].values[0]), float(out["reverse"].values[0])
    assert abs(fwd - truth) < 1e-3 * truth  # the fit works ...
    assert abs(fwd - rev) < 1e-8 * truth  # ... and does not depend on the mode


def test_train_same_result_either_mode():
    x = jnp.linspace(-1.0, 1.0, 32)
    data = {"x": x, "y": 3.0 * x + 1.0}
    loss = lambda w, b: jnp.mean((w[0] * b["x"] + jnp.sin(w[1]) - b["y"]) ** 2)
    out = {}
    for mode, opt in [(m, o) for m in ("forward", "reverse") for o in ("adam", "lbfgs")]:
        optimizer = optax.adam(0.05) if opt == "adam" else optax.lbfgs()
        w, _ = fit.train(
            jnp.zeros(2), loss, data, optimizer=optimizer, steps=40, progress=False, gradient=mode
        )
        out[mode, opt] = np.asarray(w)
    for opt in ("adam", "lbfgs"):
        np.testing.assert_allclose(out["forward", opt], out["reverse", opt], rtol=1e-9, atol=1e-12)
    assert abs(out["forward", "lbfgs"][0] - 3.0) < 1e-3
