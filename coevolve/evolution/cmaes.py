"""Separable CMA-ES (Ros & Hansen 2008): CMA-ES with a diagonal covariance matrix, so a
generation costs O(λ·n) time and the state O(n) memory, for genomes of thousands of genes.

An ask/tell component over one flat float64 vector, shaped like `OpenAIES` (coevolve.evolution
.optimisers): it knows nothing of robots, episodes or files, and it maximises (higher fitness is
better). Per generation, with C = diag(c) and the λ candidates x_k = m + σ·√c·z_k:

    m' = Σ_{i≤μ} w_i x_{i:λ}                               (the μ best, log-rank weights)
    p_σ ← (1 − c_σ) p_σ + √(c_σ(2 − c_σ)μ_eff) · (m' − m) / (σ√c)
    p_c ← (1 − c_c) p_c + h_σ √(c_c(2 − c_c)μ_eff) · (m' − m) / σ
    c   ← (1 − c_1 − c_μ) c + c_1 (p_c² + δ(h_σ) c) + c_μ Σ w_i ((x_{i:λ} − m) / σ)²
    σ   ← σ · exp(c_σ/d_σ · (‖p_σ‖ / E‖N(0, I)‖ − 1))

with the learning rates of Ros & Hansen (2008): the full CMA-ES's c_cov scaled by (n + 2)/3 for
the diagonal, split μ_cov = μ_eff between rank one and rank μ; c_c = 4/(n + 4); c_σ, d_σ of
Hansen's CSA. Each can be set instead (`c1`, `cmu`, ...).

The standard normals z of generation g are a pure function of (run seed, salt, g), as OpenAI-ES's
are, so the state is only arrays (mean, σ, c, the two paths, the generation) and a resumed run
computes the same candidates. Under a condition's mask the frozen genes are not sampled and keep
their mean, variance and path entries; σ then follows the evolving genes' path alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from coevolve.evolution.es import check_seed, check_x0

PURPOSE_CMA = 0x434D  # "CM"
"""Last word of the sampling noise's SeedSequence: ``[seed, *salt, generation, PURPOSE_CMA]``."""

_STATE_KEYS = ("mean", "sigma", "variances", "p_sigma", "p_c", "generation", "seed")


def _rate(name: str, value: float | None, upper: float = 1.0) -> None:
    if value is not None and not (math.isfinite(value) and 0 <= value <= upper):
        raise ValueError(f"{name} = {value!r}: must be in [0, {upper:g}] (or unset: the default)")


@dataclass(frozen=True)
class SepCMASettings:
    """The hyper-parameters of separable CMA-ES; unset learning rates take Ros & Hansen's."""

    popsize: int = 40
    """λ, candidates per generation: the paper's OpenAI-ES evaluates 2·20, so a generation
    costs the same episodes and a budget buys the same number of generations (Hansen's default
    4 + ⌊3 ln n⌋ is 25 for the walker's 1,470 genes; a larger λ copes better with noisy
    returns)."""
    sigma: float = 0.02
    """The initial step size σ₀ (C starts as the identity): each gene's first perturbations
    have the std of OpenAI-ES's, es.sigma = 0.02."""
    mu: int | None = None
    """Parents recombined into the new mean; unset: λ // 2."""
    c1: float | None = None
    """Rank-one learning rate; unset: c_cov_sep / μ_eff."""
    cmu: float | None = None
    """Rank-μ learning rate; unset: c_cov_sep · (1 − 1/μ_eff)."""
    cc: float | None = None
    """Cumulation of the covariance path p_c; unset: 4 / (n + 4)."""
    c_sigma: float | None = None
    """Cumulation of the step-size path p_σ; unset: (μ_eff + 2) / (n + μ_eff + 3)."""
    d_sigma: float | None = None
    """Step-size damping; unset: 1 + 2 max(0, √((μ_eff − 1)/(n + 1)) − 1) + c_σ."""

    def __post_init__(self) -> None:
        if isinstance(self.popsize, bool) or not isinstance(self.popsize, int) or \
                self.popsize < 2:
            raise ValueError(f"popsize = {self.popsize!r}: must be an integer >= 2")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"sigma = {self.sigma!r}: must be finite and > 0")
        if self.mu is not None and not (isinstance(self.mu, int) and 1 <= self.mu <= self.popsize):
            raise ValueError(f"mu = {self.mu!r}: must be an integer in [1, popsize = "
                             f"{self.popsize}] (or unset: popsize // 2)")
        for name in ("c1", "cmu", "cc", "c_sigma"):
            _rate(name, getattr(self, name))
        if self.c1 is not None and self.cmu is not None and self.c1 + self.cmu > 1:
            raise ValueError(f"c1 + cmu = {self.c1 + self.cmu}: must be <= 1")
        if self.d_sigma is not None and not (math.isfinite(self.d_sigma) and self.d_sigma > 0):
            raise ValueError(f"d_sigma = {self.d_sigma!r}: must be finite and > 0")

    @property
    def population(self) -> int:
        """Candidates per generation, λ."""
        return self.popsize


@dataclass(frozen=True)
class Strategy:
    """The constants of one run: weights and learning rates for n genes."""

    weights: np.ndarray  # μ positive weights summing to 1, best first
    mu_eff: float
    c1: float
    cmu: float
    cc: float
    c_sigma: float
    d_sigma: float

    @classmethod
    def of(cls, s: SepCMASettings, n: int) -> Strategy:
        mu = s.mu if s.mu is not None else s.popsize // 2
        w = math.log(mu + 1) - np.log(np.arange(1, mu + 1))
        w = w / w.sum()
        mu_eff = float(1.0 / np.sum(w * w))
        # Ros & Hansen (2008): the full CMA-ES's c_cov (mu_cov = mu_eff), times (n + 2)/3
        c_cov = (2 / mu_eff / (n + math.sqrt(2)) ** 2
                 + (1 - 1 / mu_eff) * min(1.0, (2 * mu_eff - 1) / ((n + 2) ** 2 + mu_eff)))
        c_cov_sep = min(1.0, c_cov * (n + 2) / 3)
        c1 = s.c1 if s.c1 is not None else c_cov_sep / mu_eff
        cmu = s.cmu if s.cmu is not None else c_cov_sep * (1 - 1 / mu_eff)
        c_sigma = s.c_sigma if s.c_sigma is not None else (mu_eff + 2) / (n + mu_eff + 3)
        d_sigma = (s.d_sigma if s.d_sigma is not None else
                   1 + 2 * max(0.0, math.sqrt((mu_eff - 1) / (n + 1)) - 1) + c_sigma)
        cc = s.cc if s.cc is not None else 4 / (n + 4)
        if c1 + cmu > 1:
            raise ValueError(f"c1 + cmu = {c1 + cmu}: must be <= 1")
        return cls(w, mu_eff, c1, cmu, cc, c_sigma, d_sigma)


def expected_norm(n: int) -> float:
    """E‖N(0, I_n)‖, to the approximation CMA-ES uses."""
    return math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))


def generation_normals(seed: int, generation: int, popsize: int, n_params: int,
                       salt: tuple[int, ...] = ()) -> np.ndarray:
    """The (λ, n) standard normals z of one generation: a function of (seed, salt, generation)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, *salt, generation, PURPOSE_CMA]))
    return rng.standard_normal((popsize, n_params))


class SepCMAES:
    """Ask/tell separable CMA-ES over a flat parameter vector, maximising the fitness.

    ``ask()`` gives the λ candidates of the current generation (the same rows on every call),
    ``tell(fitness)`` updates the distribution and advances :attr:`generation`; :attr:`centroid`
    is the distribution's mean.
    """

    def __init__(self, x0: np.ndarray, settings: SepCMASettings | None = None, *, seed: int,
                 salt: tuple[int, ...] = ()) -> None:
        self.settings = settings or SepCMASettings()
        self.seed = check_seed(seed)
        self.salt = tuple(int(w) for w in salt)
        mean = check_x0(x0)
        n = mean.shape[0]
        self.strategy = Strategy.of(self.settings, n)
        self._mean = mean
        self._sigma = float(self.settings.sigma)
        self._c = np.ones(n)
        self._p_sigma = np.zeros(n)
        self._p_c = np.zeros(n)
        self._generation = 0
        self._mask: np.ndarray | None = None
        self._z: np.ndarray | None = None  # z of self._generation, drawn on demand

    @property
    def n_params(self) -> int:
        return self._mean.shape[0]

    @property
    def population(self) -> int:
        return self.settings.popsize

    @property
    def generation(self) -> int:
        """Generations told so far; the next ``ask()`` belongs to this generation index."""
        return self._generation

    @property
    def centroid(self) -> np.ndarray:
        """A copy of the distribution's mean."""
        return self._mean.copy()

    @property
    def sigma(self) -> float:
        return self._sigma

    @property
    def variances(self) -> np.ndarray:
        """A copy of the diagonal of C (the step of gene i has std σ·√c_i)."""
        return self._c.copy()

    def set_mask(self, mask: np.ndarray | None) -> None:
        """Evolve only the genes where `mask` is true, from this generation on (None: all)."""
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.n_params,):
                raise ValueError(f"mask has shape {mask.shape}, expected ({self.n_params},)")
        self._mask = mask

    def _steps(self) -> np.ndarray:
        """σ·√c·z of this generation's candidates (zero on frozen genes)."""
        if self._z is None:
            self._z = generation_normals(self.seed, self._generation, self.population,
                                         self.n_params, self.salt)
        step = self._sigma * np.sqrt(self._c) * self._z
        return step if self._mask is None else step * self._mask

    def ask(self) -> np.ndarray:
        """The (λ, n) candidates m + σ·√c·z_k."""
        return self._mean + self._steps()

    def tell(self, fitness: np.ndarray) -> None:
        """Update the distribution from the fitness of this generation's candidates (in
        ``ask()`` order; higher is better)."""
        f = np.asarray(fitness, dtype=np.float64)
        if f.shape != (self.population,):
            raise ValueError(f"fitness has shape {f.shape}, expected ({self.population},): one "
                             "value per candidate of ask()")
        bad = np.flatnonzero(~np.isfinite(f))
        if bad.size:
            raise ValueError(f"fitness[{bad[0]}] = {f[bad[0]]} is not finite")
        self.update(self._steps() / self._sigma, f)

    def update(self, y: np.ndarray, fitness: np.ndarray) -> None:
        """One generation's update from the candidates' steps y_k = (x_k − m)/σ and their
        fitness (what `tell` does with its own candidates; a test feeds another library's)."""
        k = self.strategy
        best = np.argsort(-fitness, kind="stable")[: k.weights.shape[0]]  # ties: lower index
        y_w = k.weights @ y[best]
        active = self._mask if self._mask is not None else np.ones(self.n_params, bool)
        n = int(active.sum())
        t = self._generation + 1
        mean = self._mean + self._sigma * y_w
        p_sigma = ((1 - k.c_sigma) * self._p_sigma
                   + math.sqrt(k.c_sigma * (2 - k.c_sigma) * k.mu_eff) * y_w / np.sqrt(self._c))
        norm = float(np.linalg.norm(p_sigma[active]))
        chi = expected_norm(max(n, 1))
        h_sigma = norm / math.sqrt(1 - (1 - k.c_sigma) ** (2 * t)) < (1.4 + 2 / (n + 1)) * chi
        p_c = (1 - k.cc) * self._p_c
        if h_sigma:
            p_c = p_c + math.sqrt(k.cc * (2 - k.cc) * k.mu_eff) * y_w
        delta = 0.0 if h_sigma else k.cc * (2 - k.cc)
        c = ((1 - k.c1 - k.cmu + k.c1 * delta) * self._c + k.c1 * p_c * p_c
             + k.cmu * (k.weights @ (y[best] * y[best])))
        if self._mask is not None:  # frozen genes keep their mean, variance and paths
            mean, c, p_sigma, p_c = (np.where(active, new, old) for new, old in
                                     ((mean, self._mean), (c, self._c),
                                      (p_sigma, self._p_sigma), (p_c, self._p_c)))
        if n:
            self._sigma *= math.exp(k.c_sigma / k.d_sigma * (norm / chi - 1))
        self._mean, self._c, self._p_sigma, self._p_c = mean, c, p_sigma, p_c
        self._generation = t
        self._z = None

    def state_dict(self) -> dict[str, np.ndarray]:
        """Everything a resume needs, as plain arrays for ``np.savez`` (no pickle)."""
        return {"mean": self._mean.copy(), "sigma": np.array(self._sigma),
                "variances": self._c.copy(), "p_sigma": self._p_sigma.copy(),
                "p_c": self._p_c.copy(), "generation": np.array(self._generation, dtype=np.int64),
                "seed": np.array(self.seed, dtype=np.int64)}

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        """Restore :meth:`state_dict`; later asks and tells are bit-identical to the original's.
        Refuses a state of another length or another run seed."""
        missing = [k for k in _STATE_KEYS if k not in state]
        if missing:
            raise ValueError(f"sep-CMA-ES state lacks {missing}; expected keys "
                             f"{list(_STATE_KEYS)}")
        arrays = {}
        for key in ("mean", "variances", "p_sigma", "p_c"):
            a = np.array(state[key], dtype=np.float64, copy=True)
            if a.shape != (self.n_params,) or not np.all(np.isfinite(a)):
                raise ValueError(f"sep-CMA-ES state {key} has shape {a.shape} or non-finite "
                                 f"values; expected {self.n_params} finite values")
            arrays[key] = a
        sigma = float(np.asarray(state["sigma"]))
        if not (math.isfinite(sigma) and sigma > 0) or np.any(arrays["variances"] <= 0):
            raise ValueError("sep-CMA-ES state has a step size or variance that is not > 0")
        generation, seed = np.asarray(state["generation"]), np.asarray(state["seed"])
        if generation.shape != () or not np.issubdtype(generation.dtype, np.integer) or \
                int(generation) < 0:
            raise ValueError(f"sep-CMA-ES state generation must be an integer >= 0, got "
                             f"{generation!r}")
        if seed.shape != () or int(seed) != self.seed:
            raise ValueError(f"sep-CMA-ES state is for seed {seed!r}, this optimiser has seed "
                             f"{self.seed}")
        self._mean, self._c = arrays["mean"], arrays["variances"]
        self._p_sigma, self._p_c = arrays["p_sigma"], arrays["p_c"]
        self._sigma = sigma
        self._generation = int(generation)
        self._z = None
