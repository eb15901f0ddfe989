"""Forward- or reverse-mode gradients of a scalar loss, picked by the parameter count.

Reverse mode (`jax.value_and_grad`) costs one backward sweep whatever the parameter count; through
`je.simulate` that sweep costs about 10-12 forward passes on a CPU (benchmarks/gradient_cost.py).
Forward mode (`jax.jacfwd`: one tangent per parameter, vectorised with vmap, the forward pass
carried along once) costs more per tangent the fewer there are: through `je.simulate` in float64
about 8 forward passes for one tangent, 17 for eight, 20 for sixteen (benchmarks/fit_speed.py).
`mode="auto"` picks forward mode for at most `FORWARD_MAX_PARAMS` scalar parameters: a rule, not
a timing, so that the choice is the same at every trace and inside `jit`.
"""

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp


__all__ = ["FORWARD_MAX_PARAMS", "choose_mode", "forward_gradient", "parameter_count"]
__all__ += ["value_and_grad"]

# At most this many scalar parameters: forward mode. Through je.simulate (dmb-i4, float64,
# benchmarks/results/fit_speed.json) the reverse sweep runs in 11.0 forward passes, forward mode
# in 8.0 / 8.5 / 12.3 / 16.9 for 1 / 2 / 4 / 8 tangents (the implicit solver's tangent solves are
# not free), so forward wins the run time up to 2; it compiles in well under half the
# reverse sweep's time at any of these counts, which a short fit may weigh instead (gradient=).
FORWARD_MAX_PARAMS = 2

_MODES = ("auto", "forward", "reverse")


def parameter_count(params: Any) -> int:
    """The number of scalar parameters: the sizes of the inexact array leaves of `params`.

    Example:
        ```python
        import jax.numpy as jnp
        from fit.training.gradient_mode import parameter_count
        parameter_count({"a": jnp.zeros(3), "b": jnp.ones((2, 2)), "n": 4})   # 7
        ```
    """
    leaves = jax.tree_util.tree_leaves(eqx.filter(params, eqx.is_inexact_array))
    return int(sum(leaf.size for leaf in leaves))


def choose_mode(mode: str, n_params: int, threshold: int = FORWARD_MAX_PARAMS) -> str:
    """ "forward" or "reverse": `mode` itself, or for "auto" forward when `n_params <= threshold`.

    Example:
        ```python
        from fit.training.gradient_mode import choose_mode
        choose_mode("auto", 2), choose_mode("auto", 50), choose_mode("reverse", 2)
        # ('forward', 'reverse', 'reverse')
        ```
    """
    if mode not in _MODES:
        raise ValueError(f"gradient must be one of {_MODES}, got {mode!r}")
    if mode != "auto":
        return mode
    return "forward" if n_params <= threshold else "reverse"


def _forward_value_and_grad(fn, params, args, kwargs):
    diff, static = eqx.partition(params, eqx.is_inexact_array)

    def both(d):
        value = fn(eqx.combine(d, static), *args, **kwargs)
        return value, value

    grad, value = jax.jacfwd(both, has_aux=True)(diff)
    if jnp.ndim(value) != 0:
        raise ValueError(f"gradient: the loss must be a scalar, got shape {jnp.shape(value)}")
    return value, grad


def value_and_grad(fn: Callable[..., jax.Array], mode: str = "auto") -> Callable[..., Any]:
    """`fn(params, *args) -> scalar` to `(params, *args) -> (value, gradient)`, as
    `eqx.filter_value_and_grad` (gradient w.r.t. the inexact arrays of `params`, None elsewhere).

    `mode`: "reverse" (one backward sweep), "forward" (`jax.jacfwd`, one vectorised tangent per
    scalar parameter, the value from the same pass) or "auto" (`choose_mode` on the count).

    Example:
        ```python
        import jax.numpy as jnp
        from fit.training.gradient_mode import value_and_grad
        loss = lambda p, x: jnp.sum((p["a"] * x + p["b"]) ** 2)
        params = {"a": jnp.array(2.0), "b": jnp.ones(2)}
        value, grad = value_and_grad(loss, mode="forward")(params, jnp.arange(2.0))
        # value 10.0, grad {"a": 6.0, "b": [2.0, 6.0]}
        ```
    """
    choose_mode(mode, 0)  # validate early

    def run(params, *args, **kwargs):
        m = choose_mode(mode, parameter_count(params))
        if m == "reverse":
            return eqx.filter_value_and_grad(fn)(params, *args, **kwargs)
        return _forward_value_and_grad(fn, params, args, kwargs)

    return run


def forward_gradient(fn: Callable[..., jax.Array]) -> Callable[..., jax.Array]:
    """`fn(params, *args) -> scalar` whose reverse-mode derivative (`jax.grad`, optax's line
    searches, optimistix) w.r.t. `params` is computed by forward mode: the gradient is formed
    with the value, one tangent per scalar parameter; `args` are not differentiated.

    Example:
        ```python
        import jax, jax.numpy as jnp
        from fit.training.gradient_mode import forward_gradient
        loss = forward_gradient(lambda p, x: jnp.sum(jnp.sin(p * x)))
        jax.grad(loss)(jnp.array([1.0, 2.0]), jnp.array([0.5, 1.5]))   # = x cos(p x)
        ```
    """

    @eqx.filter_custom_vjp
    def wrapped(params, *args):
        return fn(params, *args)

    def fwd(perturbed, params, *args):
        del perturbed
        value, grad = _forward_value_and_grad(fn, params, args, {})
        return value, grad

    def bwd(grad, cotangent, perturbed, params, *args):
        del perturbed, params, args
        return jax.tree_util.tree_map(lambda g: cotangent * g, grad)

    wrapped.def_fwd(fwd)
    wrapped.def_bwd(bwd)
    return wrapped
