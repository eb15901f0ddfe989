"""Reverse mode through the fast solver: every `adjoint` gives the same gradient (rounding) as the
step-recomputing one and as central differences; bad names and forward mode fail clearly."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxengine as je
from jaxengine.simulator.packed_adjoint import packed_vjp


SPEC = je.presets.get("si-1cyl")
OP = je.OperatingPoint(speed_rpm=2500.0, intake_pressure_bar=0.9, spark_advance_deg=20.0)
FAST = dict(n_cycles=1, key=jax.random.key(0), warmup_cycles=1, step_deg=1.0)


def _loss(x, adjoint):
    """pmax + IMEP (bar) as a function of four spec scalars (Wiebe, heat transfer, crank)."""
    spec = eqx.tree_at(
        lambda s: (
            s.combustion.duration_deg_ref,
            s.combustion.wiebe_m,
            s.heat_transfer.scale,
            s.crank.inertia,
        ),
        SPEC,
        (x[0], x[1], x[2], SPEC.crank.inertia.at[0].multiply(x[3])),
    )
    res = je.simulate(spec, OP, solver=je.LinearlyImplicitTrapezoid(adjoint=adjoint), **FAST)
    return res.pmax_pa[0, 0] / 1e5 + res.imep_pa[0, 0] / 1e5


def test_adjoints_agree_with_each_other_and_central_differences():
    c = SPEC.combustion
    x0 = jnp.array([float(c.duration_deg_ref), float(c.wiebe_m), 1.0, 1.0])
    grads = {
        a: np.asarray(jax.jit(jax.grad(lambda x, a=a: _loss(x, a)))(x0))
        for a in ("recompute", "store", "packed")
    }
    for a in ("store", "packed"):
        np.testing.assert_allclose(grads[a], grads["recompute"], rtol=1e-9, atol=1e-12)
    fwd = jax.jit(lambda x: _loss(x, "store"))
    for j in range(x0.size):
        h = 1e-5 * float(x0[j])
        e = jnp.zeros_like(x0).at[j].set(h)
        fd = (float(fwd(x0 + e)) - float(fwd(x0 - e))) / (2 * h)
        assert abs(fd) > 1e-6, (j, fd)  # a real sensitivity, not a zero matched by a zero
        assert abs(grads["packed"][j] - fd) <= 1e-4 * abs(fd) + 1e-7, (j, grads["packed"][j], fd)


def test_packed_vjp_matches_autodiff_on_mixed_inputs():
    def f(x, y, i):
        return jnp.sin(x) * y / x[i], {"a": jnp.where(x > 0.5, x, 2.0 * x)}

    def loss(fn, x, y):
        out = fn(x, y, jnp.int32(1))
        return out[0].sum() + jnp.sum(out[1]["a"] ** 2)

    x, y = jnp.array([0.3, 0.7, 1.2]), jnp.asarray(2.0)
    got = jax.grad(lambda x, y: loss(lambda *a: packed_vjp(f, *a), x, y), (0, 1))(x, y)
    want = jax.grad(lambda x, y: loss(f, x, y), (0, 1))(x, y)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-12)


def test_unknown_adjoint_names_the_option():
    with pytest.raises(ValueError, match="adjoint"):
        je.LinearlyImplicitTrapezoid(adjoint="fast")
