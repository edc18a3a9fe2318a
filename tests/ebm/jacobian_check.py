"""Central-difference Jacobians and random physically meaningful states (shared by the tests)."""
import numpy as np


def central_difference(fun, x, rel_step=1e-6):
    """d fun / dx by central differences, step rel_step * max(1, |x_j|)."""
    y0 = fun(x)
    J = np.zeros((y0.size, x.size))
    for j in range(x.size):
        h = rel_step * max(1.0, abs(x[j]))
        e = np.zeros_like(x)
        e[j] = h
        J[:, j] = (fun(x + e) - fun(x - e)) / (2 * h)
    return J


def random_state(layout, rng):
    """A state of ``layout`` inside the flight envelope (any attitude), random Gauss-Markov and calibrations."""
    x = np.zeros(layout.n)
    x[layout.VEL] = [rng.uniform(12.0, 70.0), rng.uniform(-15.0, 15.0), rng.uniform(-10.0, 25.0)]
    x[layout.RATES] = rng.uniform(-2.0, 2.0, 3)
    q = rng.normal(size=4)
    x[layout.QUAT] = q / np.linalg.norm(q)
    x[layout.ZPOS] = -rng.uniform(0.0, 4000.0)
    x[layout.GM] = rng.normal(scale=15.0, size=18)
    x[layout.CAL] = rng.normal(scale=0.05, size=layout.CAL.stop - layout.CAL.start)
    return x


def max_relative_error(analytic, numeric):
    """max |A - N| / max |A| (the error relative to the Jacobian's scale)."""
    return float(np.max(np.abs(analytic - numeric)) / np.max(np.abs(analytic)))


def worst_jacobian_error(fun, jac, states) -> float:
    """Largest :func:`max_relative_error` of ``jac(x)`` against central differences of ``fun`` over ``states``."""
    return max(max_relative_error(jac(x), central_difference(fun, x)) for x in states)
