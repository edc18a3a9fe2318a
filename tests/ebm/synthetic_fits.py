"""Synthetic subspace data shared by the regression and diagnosis tests, with their truth written out here."""
from __future__ import annotations

import numpy as np


def cubic_roll_damping(n: int = 600, seed: int = 2) -> dict:
    """``n`` independent samples (no t) of Cl = -0.1 beta - 0.4 p_hat + 40 p_hat^3 + N(0, 0.001^2), with alpha,
    beta, the rates and da drawn at random: a roll damping no candidate term describes (no cube among them)."""
    rng = np.random.default_rng(seed)
    d = {"alpha": rng.uniform(0.05, 0.1, n), "beta": rng.uniform(-0.1, 0.1, n), "p_hat": rng.uniform(-0.12, 0.12, n),
         "q_hat": rng.normal(0, 0.01, n), "r_hat": rng.normal(0, 0.01, n), "alpha_dot_hat": rng.normal(0, 0.01, n),
         "da": rng.normal(0, 0.05, n)}
    d["Cl"] = -0.1 * d["beta"] - 0.4 * d["p_hat"] + 40.0 * d["p_hat"] ** 3 + rng.normal(0, 0.001, n)
    return d
