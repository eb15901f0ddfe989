"""Reverse mode through one solver step with its residuals stored as one array per dtype.

`jax.checkpoint(step, policy=nothing_saveable)` stores only the state per step, so the backward
pass runs the step's forward again before transposing it. Storing every intermediate instead
(no checkpoint) writes each of the step's few hundred tiny intermediates into its own stacked
buffer: one kernel per residual per step. `packed_vjp` does neither: a `jax.custom_vjp` whose
forward linearises the step (`jax.vjp`) and concatenates the linearisation's residuals into one
flat array per dtype, so a step stores 2-3 arrays, and whose backward slices them apart and
applies the transposed linearisation, with no recomputation. The gradient is JAX's own (same
linearisation), to rounding.

A `custom_vjp` cannot be differentiated in forward mode (`jax.jvp`, `jax.jacfwd`): forward-mode
callers use `LinearlyImplicitTrapezoid(adjoint="recompute")`.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp


def packed_vjp(fn, *args):
    """`fn(*args)`, reverse-differentiated with packed residuals (see the module docstring).

    Differentiable inputs are the floating-point arrays among `args`' leaves; other array leaves
    (integer, boolean) get no cotangent, and non-array leaves are static.

    !!! example
        ```python
        import jax, jax.numpy as jnp
        from jaxengine.simulator.packed_adjoint import packed_vjp
        f = lambda x, y: jnp.sin(x) * y
        g = jax.grad(lambda x: packed_vjp(f, x, 2.0).sum())(jnp.ones(3))  # 2 cos(1)
        ```
    """
    leaves, treedef = jax.tree_util.tree_flatten(args)
    dyn = [i for i, leaf in enumerate(leaves) if eqx.is_array(leaf)]
    diff = [i for i in dyn if jnp.issubdtype(jnp.result_type(leaves[i]), jnp.inexact)]
    layout = {}  # the residuals' structure, filled when the forward is traced

    def call(float_leaves, other_leaves):
        full = list(leaves)
        for i, v in zip(diff, float_leaves):
            full[i] = v
        for i, v in zip([i for i in dyn if i not in diff], other_leaves):
            full[i] = v
        return fn(*jax.tree_util.tree_unflatten(treedef, full))

    @jax.custom_vjp
    def run(float_leaves, other_leaves):
        return call(float_leaves, other_leaves)

    def run_fwd(float_leaves, other_leaves):
        out, vjp = jax.vjp(lambda f: call(f, other_leaves), float_leaves)
        res, res_def = jax.tree_util.tree_flatten(vjp)
        groups = {}
        for k, r in enumerate(res):
            if eqx.is_array(r):
                groups.setdefault(jnp.result_type(r), []).append(k)
        layout["def"], layout["res"], layout["groups"] = res_def, res, groups
        layout["shapes"] = {k: jnp.shape(r) for k, r in enumerate(res) if eqx.is_array(r)}
        packed = tuple(jnp.concatenate([jnp.ravel(res[k]) for k in ks]) for ks in groups.values())
        return out, (packed, other_leaves)

    def run_bwd(saved, ct):
        packed, other_leaves = saved
        res = list(layout["res"])
        for flat, ks in zip(packed, layout["groups"].values()):
            start = 0
            for k in ks:
                size = math.prod(layout["shapes"][k])
                res[k] = flat[start : start + size].reshape(layout["shapes"][k])
                start += size
        vjp = jax.tree_util.tree_unflatten(layout["def"], res)
        (ct_float,) = vjp(ct)
        return ct_float, jax.tree_util.tree_map(lambda _: None, other_leaves)

    run.defvjp(run_fwd, run_bwd)
    other = [leaves[i] for i in dyn if i not in diff]
    return run([leaves[i] for i in diff], other)
