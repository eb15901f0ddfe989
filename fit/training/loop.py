"""The one training loop of jaxengine: optax + a value and gradient, one jit region per step.

Every gradient-trained model (the optax crank fit, the TDNN, the LOLIMOT fine-tuning) goes through
`train`. A step draws its batch (a random minibatch of fixed data, or a freshly simulated batch from
`sample(key)`), evaluates the loss and its gradient (reverse mode, or forward mode for few
parameters: `fit.training.gradient_mode`), and applies the optimiser update, all inside
one module-level `eqx.filter_jit` taking the loss, the optimiser, the model and the batch, so a
repeat `train` with the same loss, optimiser object and shapes compiles nothing. The losses stay
on the device and come back every `val_every` steps (and at the text progress line's steps).
Validation runs every `val_every` steps; the best model on validation is
kept, and training stops early when it has not improved for `patience` validations.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from fit.training.gradient_mode import choose_mode, forward_gradient, parameter_count
from fit.training.progress import Progress, TextProgress, as_progress


__all__ = ["TrainReport", "train", "minibatch"]


@dataclasses.dataclass(frozen=True)
class TrainReport:
    """What a training run did.

    Attributes:
        steps: optimiser steps taken.
        train_loss: loss of each step's batch, [steps] (before that step's update).
        val_steps: the steps at which validation ran, [n_val].
        val_loss: validation loss at those steps, [n_val] (empty without validation data).
        best_step: step whose model is returned (the last one without validation).
        best_loss: validation loss of the returned model (train loss without validation).
        stopped_early: True when `patience` validations passed without improvement.
        converged: True when the final loss is finite.
        wall_s: seconds of the whole run, compile included; compile_s: seconds of the first step.
    """

    steps: int
    train_loss: np.ndarray
    val_steps: np.ndarray
    val_loss: np.ndarray
    best_step: int
    best_loss: float
    stopped_early: bool
    converged: bool
    wall_s: float
    compile_s: float

    def summary(self) -> str:
        """One line for logs and the CLI."""
        stop = "early stop" if self.stopped_early else "all steps"
        return (
            f"{self.steps} steps ({stop}), best loss {self.best_loss:.4g} "
            f"at step {self.best_step}, "
            f"{self.wall_s:.1f} s (compile {self.compile_s:.1f} s)"
        )


def minibatch(data: Any, batch_size: int, key: jax.Array) -> Any:
    """A random minibatch (without replacement) along the leading axis of every leaf of `data`.

    >>> import jax, jax.numpy as jnp
    >>> minibatch({"x": jnp.arange(10.0)}, 4, jax.random.key(0))["x"].shape
    (4,)
    """
    n = jax.tree_util.tree_leaves(data)[0].shape[0]
    index = jax.random.choice(key, n, (batch_size,), replace=False)
    return jax.tree_util.tree_map(lambda leaf: leaf[index], data)


@functools.cache
def _default_optimizer():
    """`optax.adam(1e-3)`, one object, so that the compiled step is reused across calls."""
    return optax.adam(1e-3)


def _check_data(data: Any, name: str) -> int:
    leaves = jax.tree_util.tree_leaves(data)
    if not leaves:
        raise ValueError(
            f"{name} has no arrays; pass a pytree of arrays with a leading sample axis"
        )
    sizes = {np.shape(leaf)[0] if np.ndim(leaf) else None for leaf in leaves}
    if len(sizes) != 1 or None in sizes:
        raise ValueError(
            f"{name}: every array needs the same leading (sample) axis; "
            f"got leading sizes {sorted(map(str, sizes))}"
        )
    return int(sizes.pop())


@eqx.filter_jit
def _train_step(
    loss_fn, static, optimizer, mode, sample, batch_size, p, state, step_key, data, live
):
    """One optimiser step, compiled once per loss, optimiser, model structure and shapes (a
    repeat `train` with the same ones compiles nothing). `live` False (a non-finite loss at an
    earlier step) leaves the model and the optimiser state as they are."""

    def loss_of(q, batch):
        return loss_fn(eqx.combine(q, static), batch)

    # the loss as differentiated: forward mode answers reverse-mode requests too (the line
    # searches of optax.lbfgs differentiate `value_fn` themselves)
    diff_loss = forward_gradient(loss_of) if mode == "forward" else loss_of
    if sample is not None:
        batch = sample(step_key)
    elif batch_size is None:
        batch = data
    else:
        batch = minibatch(data, batch_size, step_key)
    value, grads = eqx.filter_value_and_grad(diff_loss)(p, batch)
    if isinstance(optimizer, optax.GradientTransformationExtraArgs):
        # line-search optimisers (optax.lbfgs) take the loss itself; others ignore it
        updates, new_state = optimizer.update(
            grads, state, p, value=value, grad=grads, value_fn=lambda q: diff_loss(q, batch)
        )
    else:
        updates, new_state = optimizer.update(grads, state, p)
    new_p = eqx.apply_updates(p, updates)
    keep = lambda new, old: jnp.where(live, new, old) if eqx.is_array(new) else new
    new_p, new_state = jax.tree_util.tree_map(keep, (new_p, new_state), (p, state))
    return new_p, new_state, value, live & jnp.isfinite(value)


@eqx.filter_jit
def _validate(loss_fn, static, p, batch):
    return loss_fn(eqx.combine(p, static), batch)


def train(
    model: Any,
    loss_fn: Callable[[Any, Any], jax.Array],
    data: Any = None,
    *,
    sample: Callable[[jax.Array], Any] | None = None,
    optimizer: optax.GradientTransformation | None = None,
    steps: int = 1000,
    batch_size: int | None = None,
    val_data: Any = None,
    val_every: int = 50,
    patience: int | None = 10,
    key: jax.Array | None = None,
    trainable: Callable[[Any], bool] = eqx.is_inexact_array,
    progress: bool | Progress | None = True,
    description: str = "training",
    gradient: str = "auto",
) -> tuple[Any, TrainReport]:
    """Minimise `loss_fn(model, batch)` by gradient descent; return the best model and a report.

    Args:
        model: an equinox module (or any pytree); its leaves where `trainable(leaf)` are trained
            (default: every inexact array), the rest is held fixed.
        loss_fn: `(model, batch) -> scalar`, jit-traceable.
        data: fixed training data, a pytree of arrays with a leading sample axis. With `batch_size`
            each step uses a random minibatch of it; without, the whole of it.
        sample: instead of `data`, `key -> batch`, traced into the jitted step, so each step
            trains on a freshly drawn (e.g. freshly simulated) batch.
        optimizer: an optax transformation (default `optax.adam(1e-3)`); line-search ones such
            as `optax.lbfgs()` get the loss (`value`, `grad`, `value_fn`) as well.
        steps: the most optimiser steps.
        val_data: validation batch (same structure as a batch); enables best-model selection and
            early stopping.
        val_every, patience: validate every `val_every` steps; stop after `patience` validations
            without improvement (None: never stop early).
        key: PRNG key for minibatches / `sample` (default key 0), so runs are reproducible.
        progress: a `(done, total)` callable told of the steps taken (the CLI passes a bar),
            True for a line on stderr with the current losses, None/False for silence.
        gradient: "reverse" (`eqx.filter_value_and_grad`), "forward" (`jax.jacfwd`, one tangent
            per trained scalar) or "auto" (`fit.training.gradient_mode.choose_mode`: forward
            for at most `FORWARD_MAX_PARAMS` trained scalars). The same gradient either way.

    >>> import jax.numpy as jnp, optax
    >>> from fit import train
    >>> x = jnp.linspace(-1.0, 1.0, 32); data = {"x": x, "y": 3.0 * x + 1.0}
    >>> loss = lambda w, b: jnp.mean((w[0] * b["x"] + w[1] - b["y"]) ** 2)
    >>> w, report = train(jnp.zeros(2), loss, data, optimizer=optax.adam(0.1), steps=300,
    ...                   progress=False)
    >>> bool(jnp.allclose(w, jnp.array([3.0, 1.0]), atol=1e-2))
    True
    """
    if (data is None) == (sample is None):
        raise ValueError(
            "train: pass exactly one of `data` (fixed arrays) or `sample` (key -> batch)"
        )
    if steps < 1:
        raise ValueError(f"train: steps must be >= 1, got {steps}")
    if data is not None:
        n = _check_data(data, "data")
        if batch_size is not None and not 1 <= batch_size <= n:
            raise ValueError(
                f"train: batch_size must be in 1..{n} (the data's sample count), got {batch_size}"
            )
    if val_data is not None:
        _check_data(val_data, "val_data")
    optimizer = _default_optimizer() if optimizer is None else optimizer
    key = jax.random.key(0) if key is None else key

    params, static = eqx.partition(model, trainable)
    opt_state = optimizer.init(params)
    mode = choose_mode(gradient, parameter_count(params))
    fixed = (loss_fn, static, optimizer, mode, sample, batch_size)

    train_loss = np.full(steps, np.nan)
    val_steps: list[int] = []
    val_loss: list[float] = []
    best = (math.inf, params, 0)
    bad_validations = 0
    stopped_early = False
    start = time.perf_counter()
    compile_s = 0.0

    report_progress = as_progress(progress, description)
    text = isinstance(report_progress, TextProgress)
    live = jnp.asarray(True)
    pending: list[jax.Array] = []  # this stretch's losses, still on the device
    taken = 0
    for i in range(steps):
        params, opt_state, value, live = _train_step(
            *fixed, params, opt_state, jax.random.fold_in(key, i), data, live
        )
        pending.append(value)
        last = i == steps - 1
        at_val = val_data is not None and ((i + 1) % val_every == 0 or last)
        shown = report_progress and (i % 10 == 0 or last)
        if i == 0 or at_val or last or (i + 1) % val_every == 0 or (shown and text):
            # the losses come back here only; a non-finite one froze the model at that step
            first = i + 1 - len(pending)
            train_loss[first : i + 1] = np.asarray(jnp.stack(pending))
            pending = []
            if i == 0:
                compile_s = time.perf_counter() - start
            bad = np.flatnonzero(~np.isfinite(train_loss[first : i + 1]))
            if bad.size:
                taken = first + int(bad[0]) + 1
                break
        taken = i + 1
        if at_val:
            v = float(_validate(loss_fn, static, params, val_data))
            val_steps.append(i + 1)
            val_loss.append(v)
            if v < best[0]:
                best, bad_validations = (v, params, i + 1), 0
            else:
                bad_validations += 1
                if patience is not None and bad_validations >= patience:
                    stopped_early = True
        if report_progress and (shown or stopped_early):
            if isinstance(report_progress, TextProgress):
                shown_val = f"  val {val_loss[-1]:.4g}" if val_loss else ""
                report_progress.note = f"loss {train_loss[i]:.4g}{shown_val}"
            report_progress(i + 1, steps)
        if stopped_early:
            break
    if isinstance(report_progress, TextProgress):
        report_progress.finish()

    if val_data is None:
        best = (train_loss[taken - 1], params, taken)
    best_loss, best_params, best_step = best
    report = TrainReport(
        steps=taken,
        train_loss=train_loss[:taken],
        val_steps=np.asarray(val_steps, dtype=int),
        val_loss=np.asarray(val_loss),
        best_step=int(best_step),
        best_loss=float(best_loss),
        stopped_early=stopped_early,
        converged=bool(np.isfinite(train_loss[taken - 1])),
        wall_s=time.perf_counter() - start,
        compile_s=compile_s,
    )
    return eqx.combine(best_params, static), report
