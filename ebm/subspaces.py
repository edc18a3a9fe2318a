"""The alpha/beta subspaces of Table 1 and the sample-count table in its layout.

Table 1 of the paper (ERRATA.md): angle-of-attack bands -2, 2, 5, 8, 11, 14,
17, 20, 23, 26, 30 deg (columns 1..10) and sideslip bands A 0-2, B 2-5,
C 5-8, D 8-12, E 12-17 deg; e.g. B4 is 2 <= beta < 5 and 8 <= alpha < 11.
A band includes its lower edge and excludes its upper edge.

Negative sideslip is folded onto |beta| when the grid says ``fold_sideslip``
(the default): the paper flew beta to +-17 deg and tabulates 0..17.  The
lateral quantities that change sign with beta are mirrored by the modeling
step; for counting, the fold is just |beta|.
"""
from __future__ import annotations

from dataclasses import dataclass
from string import ascii_uppercase

import numpy as np

from .aircraft import SubspaceConfig

__all__ = ["SubspaceGrid", "SampleCounts", "SubspaceSamples", "fold", "partition"]


@dataclass(frozen=True)
class SubspaceGrid:
    """Band edges [rad] in alpha and beta; subspace ids like ``B4`` (row letter, column number)."""

    alpha_edges: np.ndarray
    beta_edges: np.ndarray
    fold_sideslip: bool = True

    @classmethod
    def from_config(cls, config: SubspaceConfig) -> "SubspaceGrid":
        return cls(np.radians(config.alpha_edges_deg), np.radians(config.beta_edges_deg), config.fold_sideslip)

    @property
    def shape(self) -> tuple[int, int]:
        """(number of beta bands, number of alpha bands)."""
        return self.beta_edges.size - 1, self.alpha_edges.size - 1

    def subspace_id(self, i_beta: int, j_alpha: int) -> str:
        """The Table-1 code of row ``i_beta`` (0-based) and column ``j_alpha`` (0-based), e.g. 'B4'."""
        return f"{_row_label(i_beta)}{j_alpha + 1}"

    def locate(self, alpha, beta) -> tuple[np.ndarray, np.ndarray]:
        """Row and column index of each sample (-1 where outside the grid).

        ``alpha``, ``beta`` [rad], beta = asin(v/V); beta is folded to |beta| when the grid folds.
        """
        a = np.asarray(alpha, dtype=float)
        b = np.abs(beta) if self.fold_sideslip else np.asarray(beta, dtype=float)
        j = np.searchsorted(self.alpha_edges, a, side="right") - 1
        i = np.searchsorted(self.beta_edges, b, side="right") - 1
        n_b, n_a = self.shape
        inside = (j >= 0) & (j < n_a) & (i >= 0) & (i < n_b) & np.isfinite(a) & np.isfinite(b)
        return np.where(inside, i, -1), np.where(inside, j, -1)

    def count(self, alpha, beta) -> "SampleCounts":
        """Number of samples per subspace."""
        i, j = self.locate(alpha, beta)
        counts = np.zeros(self.shape, dtype=int)
        inside = i >= 0
        np.add.at(counts, (i[inside], j[inside]), 1)
        return SampleCounts(self, counts, int(np.count_nonzero(~inside)))


def _row_label(i: int) -> str:
    return ascii_uppercase[i] if i < 26 else f"R{i + 1}"


@dataclass(frozen=True)
class SampleCounts:
    """Samples per subspace (rows beta bands, columns alpha bands) and how many fell outside."""

    grid: SubspaceGrid
    counts: np.ndarray
    outside: int

    def cells_with_at_least(self, n: int) -> int:
        """Number of subspaces holding at least ``n`` samples."""
        return int(np.count_nonzero(self.counts >= n))

    def as_dict(self) -> dict:
        """{subspace id: count} with the band edges in degrees."""
        n_b, n_a = self.grid.shape
        return {
            "alpha_edges_deg": np.degrees(self.grid.alpha_edges).round(6).tolist(),
            "beta_edges_deg": np.degrees(self.grid.beta_edges).round(6).tolist(),
            "fold_sideslip": self.grid.fold_sideslip,
            "counts": {self.grid.subspace_id(i, j): int(self.counts[i, j]) for i in range(n_b) for j in range(n_a)},
            "outside": self.outside,
        }

    def format(self, title: str = "Number of samples in each subspace (Table 1 layout)") -> str:
        """The table as text, laid out like the paper's Table 1."""
        ae = np.degrees(self.grid.alpha_edges)
        be = np.degrees(self.grid.beta_edges)
        n_b, n_a = self.grid.shape
        beta_name = "|beta|" if self.grid.fold_sideslip else "beta"
        cols = [f"{ae[j]:g}..{ae[j + 1]:g}" for j in range(n_a)]
        w = max(6, max(len(c) for c in cols) + 1)
        lines = [title, f"{'alpha [deg]':>18s}" + "".join(f"{c:>{w}s}" for c in cols)]
        lines.append(f"{'column':>18s}" + "".join(f"{j + 1:>{w}d}" for j in range(n_a)))
        for i in range(n_b):
            label = f"{_row_label(i)}  {be[i]:g}..{be[i + 1]:g} deg"
            lines.append(f"{label:>18s}" + "".join(f"{self.counts[i, j]:>{w}d}" for j in range(n_a)))
        lines.append(
            f"{beta_name} rows, alpha columns; {int(self.counts.sum())} samples inside, {self.outside} outside the grid; "
            f"{self.cells_with_at_least(10)} of {n_a * n_b} subspaces hold >= 10 samples"
        )
        return "\n".join(lines)


# ---------------------------------------------------------------------------
# sorting the samples of all maneuvers into the subspaces


@dataclass(frozen=True)
class SubspaceSamples:
    """The samples of one subspace, merged over maneuvers (lateral quantities mirrored where beta < 0 was folded).

    ``data`` maps each quantity of the coefficient histories to an array (n,);
    ``maneuver`` (n,) names the maneuver of each sample.
    """

    id: str
    alpha_range: tuple[float, float]  # [rad]
    beta_range: tuple[float, float]  # [rad], of |beta| when folded
    data: dict
    maneuver: np.ndarray

    @property
    def n(self) -> int:
        return self.maneuver.size

    @property
    def centre(self) -> tuple[float, float]:
        """(alpha, beta) at the middle of the subspace [rad]."""
        return 0.5 * sum(self.alpha_range), 0.5 * sum(self.beta_range)


def fold(data: dict, odd=None) -> dict:
    """Mirror the sideslip-antisymmetric quantities of the samples with beta < 0 (fold onto |beta|).

    For a laterally symmetric aircraft the flight at -beta with mirrored rates
    and lateral controls is the mirror image of the flight at +beta: CY, Cl, Cn
    (and p_hat, r_hat, da, dr, the side force CC) change sign, the
    longitudinal quantities do not.
    """
    from .coefficients import LATERAL_ODD

    odd = LATERAL_ODD if odd is None else odd
    neg = data["beta"] < 0
    out = dict(data)
    for k in odd:
        if k in out:
            out[k] = np.where(neg, -out[k], out[k])
    return out


def partition(histories, grid: SubspaceGrid) -> dict[str, SubspaceSamples]:
    """Sort the samples of coefficient histories (:class:`ebm.coefficients.CoefficientHistory`) into ``grid``.

    With ``grid.fold_sideslip`` negative sideslip is folded (:func:`fold`).
    Only subspaces that receive samples appear; samples outside the grid are dropped.
    """
    if not histories:
        return {}
    names = sorted(set.intersection(*(set(h.data) for h in histories)))
    merged = {k: np.concatenate([h.data[k] for h in histories]) for k in names}
    maneuver = np.concatenate([np.full(h.n, h.maneuver, dtype=object) for h in histories])
    if grid.fold_sideslip:
        merged = fold(merged)
    i, j = grid.locate(merged["alpha"], merged["beta"])
    out = {}
    n_b, n_a = grid.shape
    for bi in range(n_b):
        for aj in range(n_a):
            sel = (i == bi) & (j == aj)
            if sel.any():
                sid = grid.subspace_id(bi, aj)
                out[sid] = SubspaceSamples(
                    id=sid,
                    alpha_range=(float(grid.alpha_edges[aj]), float(grid.alpha_edges[aj + 1])),
                    beta_range=(float(grid.beta_edges[bi]), float(grid.beta_edges[bi + 1])),
                    data={k: v[sel] for k, v in merged.items()},
                    maneuver=maneuver[sel],
                )
    return out
