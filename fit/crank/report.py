"""What the crank fit reports: the fitted values, the identifiability of the parameters (the
singular values of the log-parameter Jacobian with the nuisance projected out) and the modes."""

import dataclasses

import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from fit.crank.problem import linearisation


@dataclasses.dataclass(frozen=True)
class CrankReport:
    """What `identify_crank` did and what the data pin down.

    - `names`: the fitted parameters (`inertia[0]`, ..., `stiffness[0]`, ..., `damping[0]`, ...).
    - `singular_values`, `singular_vectors` [P, P] (rows: right singular vectors, combinations of
      log-parameters): of the log-parameter Jacobian of the weighted residual, with the nuisance
      parameters (initial states, loads) projected out.
    - `unidentifiable`: the combinations with sigma_k / sigma_1 < `threshold`, as text.
    - `natural_frequencies_hz`, `modal_damping`: of the fitted train (`je.modal_analysis`).
    - `iterations`, `initial_residual`, `final_residual` (RMS of the weighted residual; 1 means
      the noise level when `noise_rad_s` is the sensor noise), `converged`, `message`,
      `at_bounds` (names of parameters on their bounds), `total_inertia` (kg m^2),
      `load_torque` [n_ops, n_cycles] N m, `method`, `train_report` (optax only).
    - `crb_std`: Cramer-Rao bound, the standard deviation of each combination
      `singular_vectors[k] . log p` that white noise of `noise_rad_s` leaves (1 / sigma_k; a
      relative error for small values); scale by `final_residual` when the residual is the
      better noise estimate.
    """

    names: tuple
    values: np.ndarray
    singular_values: np.ndarray
    singular_vectors: np.ndarray
    threshold: float
    unidentifiable: tuple
    natural_frequencies_hz: np.ndarray
    modal_damping: np.ndarray
    iterations: int
    initial_residual: float
    final_residual: float
    converged: bool
    message: str
    at_bounds: tuple
    total_inertia: float
    load_torque: np.ndarray
    method: str
    train_report: object = None
    crb_std: np.ndarray | None = None

    def summary(self) -> str:
        """A few lines for logs and the CLI."""
        f = ", ".join(f"{x:.1f}" for x in self.natural_frequencies_hz[1:4])
        z = ", ".join(f"{x:.3f}" for x in self.modal_damping[1:4])
        lines = [
            f"{self.method}: {'converged' if self.converged else 'NOT converged'} "
            f"({self.message}) after {self.iterations} iterations; RMS residual "
            f"{self.initial_residual:.4g} -> {self.final_residual:.4g}",
            f"total inertia {self.total_inertia:.5g} kg m^2; modes {f} Hz; damping {z}",
            f"sigma_min/sigma_max {self.singular_values[-1] / self.singular_values[0]:.2e}",
        ]
        if self.unidentifiable:
            lines.append("not identifiable from these data: " + "; ".join(self.unidentifiable))
        if self.at_bounds:
            lines.append("at bounds: " + ", ".join(self.at_bounds))
        return "\n".join(lines)


def parameter_names(n_l):
    return tuple(
        [f"inertia[{i}]" for i in range(n_l)]
        + [f"stiffness[{i}]" for i in range(n_l - 1)]
        + [f"damping[{i}]" for i in range(n_l - 1)]
    )


def identifiability(problem, y, args, jac=None):
    """Singular values / right vectors of d(residual)/d(log p), nuisance projected out; `jac`:
    d(residual)/d(y) at `y` when already formed (else linearised here)."""
    jac = np.asarray(linearisation(problem, y, args)[1] if jac is None else jac, float)
    mark = {k: jnp.zeros_like(v) if k != "z" else jnp.ones_like(v) for k, v in y.items()}
    is_z = np.asarray(ravel_pytree(mark)[0]) > 0.5
    # columns of z: d r / d z; d logp / d z = 1 - tanh^2
    dlog = np.asarray(1 - jnp.tanh(y["z"] / problem.bound) ** 2)
    j_p = jac[:, is_z] / np.maximum(dlog, 1e-12)
    j_n = jac[:, ~is_z]
    q, _ = np.linalg.qr(j_n / np.maximum(np.linalg.norm(j_n, axis=0), 1e-300))
    j_eff = j_p - q @ (q.T @ j_p)
    _, sv, vt = np.linalg.svd(j_eff, full_matrices=False)
    return sv, vt


def describe_combination(v, names):
    idx = np.argsort(-np.abs(v))[:4]
    return " ".join(f"{v[i]:+.2f}*log({names[i]})" for i in idx if abs(v[i]) > 0.1)


def combination_errors(report, true_values):
    """|v_k . (log p_fit - log p_true)| for every right singular vector (relative errors of the
    log-parameter combinations), in the report's order."""
    d = np.log(report.values) - np.log(np.asarray(true_values))
    return np.abs(report.singular_vectors @ d)


def crank_values(spec):
    """The 3 N_L - 2 crank parameters of a spec, in the report's order."""
    c = spec.crank
    return np.concatenate([np.asarray(c.inertia), np.asarray(c.stiffness), np.asarray(c.damping)])
