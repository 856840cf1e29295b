"""Coverage of a search box when the fitness is flat: a scrambled low-discrepancy sequence, or
novelty over the input's own descriptors.

A climb on the lanes' discrepancy d sees nothing of a defect that gives no signal until it fails:
every candidate scores within a tolerance of zero, and the climber's next generation is chosen by
noise. A portfolio arm with ``flat = "sobol"`` or ``"halton"`` (:mod:`ast_toolkit.agents.portfolio`)
spends such generations covering its parameterisation's box [-1, 1]^dim on purpose, with scipy's
quasi-Monte Carlo engines (``scipy.stats.qmc.Sobol``, ``scipy.stats.qmc.Halton``, scrambled), and
hands back to its climber once a generation shows a spread.

``flat = "novelty"`` covers the inputs rather than the box: a :class:`NoveltyCover` keeps an archive
of every candidate the arm flew with its input descriptors (amplitude, dominant frequency, the
fraction of time at full authority, the onset height, the delay:
:data:`~ast_toolkit.measures.behaviour.INPUT_DESCRIPTORS`), and a covering generation mutates the
archive's most novel candidates, novelty being the mean distance to the ``k`` nearest others in
descriptor space (Lehman and Stanley, "Abandoning Objectives: Evolution Through the Search for
Novelty Alone", Evolutionary Computation 19(2), 2011). Two parameter vectors that fly the same
input (a tone's phase, a Fourier series whose terms cancel) are one point of that space, where a
low-discrepancy sequence counts them twice.

The boundary values come first where a box is small: :func:`corners` gives its 2^dim corners (every
coordinate at -1 or +1), the extremes a robustness test plan tries before anything between them
(full authority, the top frequency, the largest delay), which an arm with ``corners = true`` flies
as its first generation.

A :class:`Cover` is a function of its seed and of how many points it has drawn, which is all its
checkpoint holds (a restored cover fast-forwards a fresh engine). A :class:`NoveltyCover` is a
function of its seed, its generator's state and its archive (an append-only history).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import qmc

#: What an arm does with a generation after a flat one: climb on (its attacker's own ask), or cover.
FLAT_MODES = ("climb", "sobol", "halton", "novelty")
#: The largest box whose corners an arm flies (2^6 = 64 candidates).
MAX_CORNER_DIM = 6


def corners(dim: int) -> np.ndarray:
    """The 2^dim corners of [-1, 1]^dim, (2^dim, dim): the boundary values of every coordinate, in
    binary order (the first coordinate alternating slowest)."""
    if not 1 <= dim <= MAX_CORNER_DIM:
        raise ValueError(f"corners of a box of {dim} dimensions; allowed: 1 to {MAX_CORNER_DIM}")
    bits = (np.arange(2**dim)[:, None] >> np.arange(dim - 1, -1, -1)[None, :]) & 1
    return 2.0 * bits - 1.0


class Cover:
    """A scrambled Sobol' or Halton sequence over [-1, 1]^dim.

    Args:
        method: ``"sobol"`` or ``"halton"``.
        dim: the box's dimension.
        seed: the scrambling's seed (a ``numpy.random.SeedSequence``).
        drawn: points already drawn (a restored cover continues after them).
    """

    def __init__(self, method: str, dim: int, seed: np.random.SeedSequence, drawn: int = 0):
        if method not in ("sobol", "halton"):
            raise ValueError(f"coverage method {method!r}; allowed: sobol, halton")
        rng = np.random.default_rng(seed)
        self.engine = qmc.Sobol(dim, scramble=True, rng=rng) if method == "sobol" else qmc.Halton(
            dim, scramble=True, rng=rng)
        self.drawn = 0
        if drawn:
            self.engine.fast_forward(drawn)
            self.drawn = drawn

    def draw(self, n: int) -> np.ndarray:
        """The next ``n`` points, (n, dim) in [-1, 1]."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Sobol's balance note for n not a power of 2
            u = self.engine.random(n)
        self.drawn += n
        return 2.0 * u - 1.0


class NoveltyCover:
    """Novelty search over input descriptors in [-1, 1]^dim (see the module docstring).

    A covering generation of ``n`` mutates the ``n`` most novel archived candidates (fewer in the
    archive: they repeat, most novel first) with a Gaussian of ``SIGMA`` per coordinate, clipped to
    the box; a quarter of it (at least one) is drawn uniformly from the box instead, so that the
    archive keeps reaching where no candidate has been. With an empty archive all of it is uniform.

    Args:
        dim: the box's dimension.
        seed: its generator's seed (a ``numpy.random.SeedSequence``).
        k: nearest neighbours in the novelty measure.
    """

    SIGMA = 0.25
    UNIFORM = 0.25

    def __init__(self, dim: int, seed: np.random.SeedSequence, k: int = 10):
        self.dim = dim
        self.k = k
        self.rng = np.random.default_rng(seed)
        self.rows: list[list[float]] = []  # archive: theta (dim) then descriptors, one row per flown candidate

    def add(self, theta: np.ndarray, descriptor: np.ndarray) -> None:
        """Archive one flown candidate and its input descriptors."""
        self.rows.append([float(x) for x in np.r_[np.asarray(theta, dtype=np.float64), descriptor]])

    def novelty(self) -> np.ndarray:
        """Each archived candidate's novelty: its mean distance to its k nearest others, (m,)."""
        desc = np.asarray(self.rows, dtype=np.float64)[:, self.dim:]
        if len(desc) < 2:
            return np.zeros(len(desc))
        k = min(self.k, len(desc) - 1)
        dist, _ = cKDTree(desc).query(desc, k=k + 1)  # each point's own (distance 0) comes first
        return dist[:, 1:].mean(axis=1)

    def draw(self, n: int) -> np.ndarray:
        """The next ``n`` candidates, (n, dim) in [-1, 1]."""
        n_uniform = n if not self.rows else max(1, int(round(self.UNIFORM * n)))
        out = [self.rng.uniform(-1.0, 1.0, size=(n_uniform, self.dim))]
        if n > n_uniform:
            theta = np.asarray(self.rows, dtype=np.float64)[:, :self.dim]
            order = np.argsort(-self.novelty(), kind="stable")  # most novel first; ties: the earliest
            parents = theta[order[np.arange(n - n_uniform) % len(order)]]
            out.insert(0, np.clip(parents + self.SIGMA * self.rng.standard_normal(parents.shape), -1.0, 1.0))
        return np.concatenate(out)


def is_flat(fitness: np.ndarray, valid: np.ndarray, tol: float) -> bool:
    """True when every valid fitness is within ``tol`` of zero (no valid one: not flat)."""
    f = np.asarray(fitness, dtype=np.float64)[np.asarray(valid, dtype=bool)]
    return bool(f.size) and bool(np.all(np.abs(f) <= tol))
