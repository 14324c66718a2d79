"""OpenAI-ES (Salimans et al. 2017) exactly as Pagliuca & Nolfi's ``salimans.py`` runs it.

An ask/tell component over one flat float64 vector; it knows nothing of robots, episodes or files.
Per generation (docs/evolution.md): ``pairs`` mirrored perturbations θ ± σε_i, centred-rank fitness
shaping, the gradient Σ w_i ε_i / (2·pairs) (not divided by σ), weight decay added to the negative
gradient, and Adam with the bias correction folded into the step size.

Fidelity choices (docs/fidelity.md): weight decay is L2 by default, the released code's 0.005·θ,
chosen by the study's decay ablation (docs/fidelity.md E1; ``decay="l1"`` gives the paper's text,
0.005·sign θ); it applies to every coordinate, as in the code. The perturbation noise of generation
g is a pure function of (run seed, g), not a continuing stream, so a resumed run needs no RNG state.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

PURPOSE_ES = 0x4553  # "ES"
"""Last word of the perturbation noise's SeedSequence: ``[seed, *salt, generation, PURPOSE_ES]``."""

Decay = Literal["l1", "l2"]

_STATE_KEYS = ("centroid", "m", "v", "generation", "seed")


@dataclass(frozen=True)
class ESSettings:
    """The ES hyper-parameters; the defaults are the paper's / released code's values."""

    pairs: int = 20
    """Mirrored perturbation pairs per generation (sampleSize): 2·pairs evaluations."""
    sigma: float = 0.02
    """Std of the parameter perturbations (noiseStdDev)."""
    stepsize: float = 0.01
    """Adam learning rate α."""
    beta1: float = 0.9
    beta2: float = 0.999
    epsilon: float = 1e-8
    """Adam's ε, added to sqrt(v) (uncorrected), as in OpenAI-ES."""
    weight_decay: float = 0.005
    """Coefficient of the decay term added to the loss gradient; 0 disables it."""
    decay: Decay = "l2"
    """``"l2"``: 0.005·θ (the released code, the default since the decay ablation);
    ``"l1"``: 0.005·sign(θ) (the paper's text, Ng 2004)."""

    def __post_init__(self) -> None:
        if isinstance(self.pairs, bool) or not isinstance(self.pairs, int) or self.pairs < 1:
            raise ValueError(f"pairs = {self.pairs!r}: must be an integer >= 1")
        positive = {"sigma": self.sigma, "stepsize": self.stepsize, "epsilon": self.epsilon}
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r}: must be finite and > 0")
        for name, value in (("beta1", self.beta1), ("beta2", self.beta2)):
            if not 0 <= value < 1:
                raise ValueError(f"{name} = {value!r}: must be in [0, 1)")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"weight_decay = {self.weight_decay!r}: must be finite and >= 0")
        if self.decay not in ("l1", "l2"):
            raise ValueError(f"decay = {self.decay!r}: must be 'l1' or 'l2'")

    @property
    def population(self) -> int:
        """Candidates per generation, 2·pairs."""
        return 2 * self.pairs


def centred_ranks(fitness: np.ndarray) -> np.ndarray:
    """Utilities u_k = r_k / (n − 1) − 0.5, evenly spaced in [−0.5, 0.5] (rank 0 = worst).

    Ties follow the reference's selection sort: among equal fitnesses the lower index gets the
    lower rank, which is exactly a stable ascending argsort.
    """
    f = np.asarray(fitness, dtype=np.float64)
    if f.ndim != 1 or f.shape[0] < 2:
        raise ValueError(f"centred_ranks needs a 1-D array of >= 2 values, got shape {f.shape}")
    ranks = np.empty(f.shape[0], dtype=np.float64)
    ranks[np.argsort(f, kind="stable")] = np.arange(f.shape[0], dtype=np.float64)
    return ranks / (f.shape[0] - 1) - 0.5


def mirrored_weights(utilities: np.ndarray) -> np.ndarray:
    """Pair weights w_i = u(θ + σε_i) − u(θ − σε_i), for candidates ordered +ε_0, −ε_0, +ε_1, …"""
    u = np.asarray(utilities, dtype=np.float64)
    if u.ndim != 1 or u.shape[0] % 2:
        raise ValueError(f"mirrored_weights needs an even-length 1-D array, got shape {u.shape}")
    return u[0::2] - u[1::2]


def generation_noise(seed: int, generation: int, pairs: int, n_params: int,
                     salt: tuple[int, ...] = ()) -> np.ndarray:
    """The (pairs, P) standard normals ε of one generation: a function of (seed, salt,
    generation)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, *salt, generation, PURPOSE_ES]))
    return rng.standard_normal((pairs, n_params))


def check_seed(seed: object) -> int:
    """A run seed as an int, or one message (an optimiser's noise is a function of it)."""
    try:
        value = operator.index(seed)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"seed = {seed!r}: must be an integer") from None
    if isinstance(seed, bool) or not 0 <= value < 2**63:
        raise ValueError(f"seed = {seed!r}: must be an integer in [0, 2**63)")
    return value


def check_x0(x0: np.ndarray) -> np.ndarray:
    """A copy of a starting point as float64, or one message naming what is wrong."""
    theta = np.array(x0, dtype=np.float64, copy=True)
    if theta.ndim != 1 or theta.shape[0] < 1:
        raise ValueError(f"x0 must be a non-empty 1-D vector, got shape {theta.shape}")
    bad = np.flatnonzero(~np.isfinite(theta))
    if bad.size:
        raise ValueError(f"x0[{bad[0]}] = {theta[bad[0]]} is not finite")
    return theta


class OpenAIES:
    """Ask/tell OpenAI-ES over a flat parameter vector.

    ``ask()`` gives the candidates of the current generation, ``tell(fitness)`` (one return per
    candidate, higher is better) moves the centroid and advances :attr:`generation`. The caller
    evaluates the centroid, picks and post-evaluates the best: none of that is the optimiser's job.
    """

    def __init__(
        self,
        x0: np.ndarray,
        *,
        seed: int,
        pairs: int = 20,
        sigma: float = 0.02,
        stepsize: float = 0.01,
        beta1: float = 0.9,
        beta2: float = 0.999,
        epsilon: float = 1e-8,
        weight_decay: float = 0.005,
        decay: Decay = "l2",
        salt: tuple[int, ...] = (),
    ) -> None:
        self.settings = ESSettings(
            pairs=pairs,
            sigma=sigma,
            stepsize=stepsize,
            beta1=beta1,
            beta2=beta2,
            epsilon=epsilon,
            weight_decay=weight_decay,
            decay=decay,
        )
        self.seed = check_seed(seed)
        self.salt = tuple(int(w) for w in salt)  # e.g. the condition: another noise stream
        theta = check_x0(x0)
        self._theta = theta
        self._m = np.zeros_like(theta)
        self._v = np.zeros_like(theta)
        self._generation = 0
        self._noise: np.ndarray | None = None  # ε of self._generation, drawn on demand
        self._noise_generation = -1
        self._mask: np.ndarray | None = None  # the coordinates that evolve (None: all)

    @classmethod
    def from_settings(cls, x0: np.ndarray, settings: ESSettings, *, seed: int,
                      salt: tuple[int, ...] = ()) -> OpenAIES:
        """The optimiser of these settings (how the registry starts one)."""
        return cls(x0, seed=seed, salt=salt, **dataclasses.asdict(settings))

    @property
    def n_params(self) -> int:
        return self._theta.shape[0]

    @property
    def population(self) -> int:
        """Candidates per generation, 2·pairs."""
        return self.settings.population

    @property
    def generation(self) -> int:
        """Generations told so far; the next ``ask()`` belongs to this generation index."""
        return self._generation

    @property
    def centroid(self) -> np.ndarray:
        """A copy of the current centre θ."""
        return self._theta.copy()

    def _epsilon(self) -> np.ndarray:
        if self._noise_generation != self._generation:
            self._noise = generation_noise(
                self.seed, self._generation, self.settings.pairs, self.n_params, self.salt
            )
            self._noise_generation = self._generation
        assert self._noise is not None
        return self._noise

    def set_mask(self, mask: np.ndarray | None) -> None:
        """Evolve only the coordinates where `mask` is true, from this generation on (None: all
        of them): the others are not perturbed and keep their value and Adam moments."""
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.n_params,):
                raise ValueError(f"mask has shape {mask.shape}, expected ({self.n_params},)")
        self._mask = mask

    def ask(self) -> np.ndarray:
        """The (2·pairs, P) candidates θ+σε_0, θ−σε_0, θ+σε_1, …; same rows on every call."""
        eps = self._epsilon()
        step = self.settings.sigma * eps
        if self._mask is not None:
            step = step * self._mask
        candidates = np.empty((self.population, self.n_params))
        np.add(self._theta, step, out=candidates[0::2])
        np.subtract(self._theta, step, out=candidates[1::2])
        return candidates

    def tell(self, fitness: np.ndarray) -> None:
        """Update θ from the fitness of this generation's candidates, in ``ask()`` order."""
        f = np.asarray(fitness, dtype=np.float64)
        if f.shape != (self.population,):
            raise ValueError(
                f"fitness has shape {f.shape}, expected ({self.population},): one value per "
                "candidate of ask()"
            )
        bad = np.flatnonzero(~np.isfinite(f))
        if bad.size:
            raise ValueError(f"fitness[{bad[0]}] = {f[bad[0]]} is not finite")
        s = self.settings
        weights = mirrored_weights(centred_ranks(f))
        grad = weights @ self._epsilon() / self.population
        theta = self._theta
        if s.decay == "l1":
            loss_grad = s.weight_decay * np.sign(theta) - grad
        else:
            loss_grad = s.weight_decay * theta - grad
        t = self._generation + 1
        a = s.stepsize * math.sqrt(1.0 - s.beta2**t) / (1.0 - s.beta1**t)
        m = s.beta1 * self._m + (1.0 - s.beta1) * loss_grad
        v = s.beta2 * self._v + (1.0 - s.beta2) * (loss_grad * loss_grad)
        new = theta - a * m / (np.sqrt(v) + s.epsilon)
        if self._mask is not None:  # frozen coordinates keep their value and moments
            m, v, new = (np.where(self._mask, x, old) for x, old in
                         ((m, self._m), (v, self._v), (new, theta)))
        self._m, self._v, self._theta = m, v, new
        self._generation = t
        self._noise = None
        self._noise_generation = -1

    def state_dict(self) -> dict[str, np.ndarray]:
        """Everything a resume needs, as plain arrays for ``np.savez`` (no pickle)."""
        return {
            "centroid": self._theta.copy(),
            "m": self._m.copy(),
            "v": self._v.copy(),
            "generation": np.array(self._generation, dtype=np.int64),
            "seed": np.array(self.seed, dtype=np.int64),
        }

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        """Restore :meth:`state_dict`; later asks and tells are bit-identical to the original's.

        Refuses a state of another length or another run seed (its future noise would differ).
        """
        missing = [k for k in _STATE_KEYS if k not in state]
        if missing:
            raise ValueError(f"ES state lacks {missing}; expected keys {list(_STATE_KEYS)}")
        arrays = {}
        for key in ("centroid", "m", "v"):
            a = np.array(state[key], dtype=np.float64, copy=True)
            if a.shape != (self.n_params,):
                raise ValueError(f"ES state {key} has shape {a.shape}, expected ({self.n_params},)")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"ES state {key} contains non-finite values")
            arrays[key] = a
        if np.any(arrays["v"] < 0):
            raise ValueError("ES state v has negative entries")
        generation = np.asarray(state["generation"])
        seed = np.asarray(state["seed"])
        if generation.shape != () or not np.issubdtype(generation.dtype, np.integer):
            raise ValueError(f"ES state generation must be an integer scalar, got {generation!r}")
        if int(generation) < 0:
            raise ValueError(f"ES state generation = {int(generation)} must be >= 0")
        if seed.shape != () or int(seed) != self.seed:
            raise ValueError(f"ES state is for seed {seed!r}, this optimiser has seed {self.seed}")
        self._theta, self._m, self._v = arrays["centroid"], arrays["m"], arrays["v"]
        self._generation = int(generation)
        self._noise = None
        self._noise_generation = -1
