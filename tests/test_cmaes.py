"""Separable CMA-ES: Ros & Hansen's constants, the update checked against the `cmaes` package's
SepCMA on the same candidates, maximisation, resume from arrays, and the condition's mask."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coevolve.evolution.cmaes import (
    PURPOSE_CMA,
    SepCMAES,
    SepCMASettings,
    Strategy,
    expected_norm,
)


def test_default_constants_are_ros_and_hansens():
    """The sep-CMA-ES settings of Ros & Hansen (2008), hand-written from the paper: weights
    ln(μ+1) − ln i, c_cov of the full CMA-ES with μ_cov = μ_eff, times (n + 2)/3."""
    n, lam = 100, 12
    k = Strategy.of(SepCMASettings(popsize=lam), n)
    mu = 6
    w = np.array([math.log(mu + 1) - math.log(i) for i in range(1, mu + 1)])
    w /= w.sum()
    mu_eff = 1 / np.sum(w**2)
    c_cov = (1 / mu_eff) * 2 / (n + 2**0.5) ** 2 + (1 - 1 / mu_eff) * min(
        1, (2 * mu_eff - 1) / ((n + 2) ** 2 + mu_eff))
    c_sep = (n + 2) / 3 * c_cov
    np.testing.assert_allclose(k.weights, w, rtol=1e-15)
    assert k.mu_eff == pytest.approx(mu_eff, rel=1e-15)
    assert k.c1 == pytest.approx(c_sep / mu_eff, rel=1e-15)
    assert k.cmu == pytest.approx(c_sep * (1 - 1 / mu_eff), rel=1e-15)
    assert k.cc == pytest.approx(4 / (n + 4))
    assert k.c_sigma == pytest.approx((mu_eff + 2) / (n + mu_eff + 3))
    assert k.d_sigma == pytest.approx(1 + 2 * max(0, ((mu_eff - 1) / (n + 1)) ** 0.5 - 1)
                                      + k.c_sigma)
    assert expected_norm(n) == pytest.approx(
        np.mean(np.linalg.norm(np.random.default_rng(0).standard_normal((20000, n)), axis=1)),
        rel=2e-3)


def _fitness(x: np.ndarray) -> np.ndarray:
    """A rotated-free, ill-scaled ellipsoid to maximise (its optimum at 1)."""
    scale = np.logspace(0, 2, x.shape[1])
    return -np.sum(scale * (x - 1.0) ** 2, axis=1)


def test_the_update_is_the_cmaes_packages_sepcma_on_the_same_candidates():
    """Our candidates and their fitness fed to cmaes.SepCMA (which minimises: −fitness) give the
    same mean, step size and diagonal covariance, generation after generation. cmaes takes the
    full CMA-ES's c1 for the rank-one rate and c_cov·(n + 2)/3 for the rank-μ rate: ours is
    given those two, all else (weights, paths, h_σ, the step size) is the same algorithm."""
    cmaes = pytest.importorskip("cmaes")
    n, lam, sigma = 40, 14, 0.3
    x0 = np.random.default_rng(1).standard_normal(n)
    ref = cmaes.SepCMA(mean=x0.copy(), sigma=sigma, population_size=lam, seed=0)
    ours = SepCMAES(x0, SepCMASettings(popsize=lam, sigma=sigma, c1=ref._c1, cmu=ref._cmu),
                    seed=7)
    noise = np.random.default_rng(2)
    for _ in range(12):
        x = ours.ask()
        f = _fitness(x) + noise.standard_normal(lam)  # noisy, like episode returns
        ref.tell([(xi.copy(), -fi) for xi, fi in zip(x, f, strict=True)])
        ours.tell(f)
        np.testing.assert_allclose(ours.centroid, ref.mean, rtol=1e-12, atol=1e-14)
        assert ours.sigma == pytest.approx(ref._sigma, rel=1e-12)
        np.testing.assert_allclose(ours.variances, ref._C, rtol=1e-12)
    assert not np.allclose(ours.variances, 1.0)  # the covariance did adapt


def test_it_maximises():
    es = SepCMAES(np.zeros(30), SepCMASettings(popsize=12, sigma=0.5), seed=3)
    start = _fitness(es.centroid[None])[0]
    for _ in range(300):
        es.tell(_fitness(es.ask()))
    end = _fitness(es.centroid[None])[0]
    assert end > start / 1e3, (start, end)  # from about -1e3 to near 0


def test_candidates_come_from_the_run_seed_and_generation():
    es = SepCMAES(np.zeros(5), SepCMASettings(popsize=4, sigma=0.1), seed=11, salt=(2,))
    z = np.random.default_rng(np.random.SeedSequence([11, 2, 0, PURPOSE_CMA])).standard_normal(
        (4, 5))
    np.testing.assert_array_equal(es.ask(), 0.1 * z)
    np.testing.assert_array_equal(es.ask(), es.ask())  # the same rows until tell
    other = SepCMAES(np.zeros(5), SepCMASettings(popsize=4, sigma=0.1), seed=11, salt=(3,))
    assert not np.array_equal(other.ask(), es.ask())


def test_a_state_of_arrays_resumes_bit_for_bit():
    x0 = np.random.default_rng(4).standard_normal(20)
    settings = SepCMASettings(popsize=8, sigma=0.2)
    straight = SepCMAES(x0, settings, seed=5)
    for _ in range(4):
        straight.tell(_fitness(straight.ask()))
    state = {k: np.array(v) for k, v in straight.state_dict().items()}
    assert all(isinstance(v, np.ndarray) and v.dtype != object for v in state.values())
    resumed = SepCMAES(x0, settings, seed=5)
    resumed.load_state_dict(state)
    for _ in range(4):
        a, b = straight.ask(), resumed.ask()
        np.testing.assert_array_equal(a, b)
        straight.tell(_fitness(a))
        resumed.tell(_fitness(b))
    assert resumed.generation == straight.generation == 8
    with pytest.raises(ValueError, match="seed"):
        SepCMAES(x0, settings, seed=6).load_state_dict(state)
    with pytest.raises(ValueError, match="lacks"):
        SepCMAES(x0, settings, seed=5).load_state_dict({"mean": state["mean"]})


def test_masked_genes_keep_their_value_variance_and_paths():
    es = SepCMAES(np.full(6, 0.5), SepCMASettings(popsize=6, sigma=0.3), seed=1)
    es.tell(_fitness(es.ask()))  # paths and variances away from their start
    before = es.state_dict()
    mask = np.array([True, True, True, True, False, False])
    es.set_mask(mask)
    x = es.ask()
    np.testing.assert_array_equal(x[:, 4:], np.broadcast_to(before["mean"][4:], (6, 2)))
    es.tell(_fitness(x))
    after = es.state_dict()
    for key in ("mean", "variances", "p_sigma", "p_c"):
        np.testing.assert_array_equal(after[key][4:], before[key][4:])
        assert not np.array_equal(after[key][:4], before[key][:4]), key


@pytest.mark.parametrize("kwargs,message", [
    ({"popsize": 1}, "popsize = 1: must be an integer >= 2"),
    ({"sigma": 0.0}, "sigma = 0.0"),
    ({"mu": 9, "popsize": 8}, "mu = 9"),
    ({"c1": 0.7, "cmu": 0.5}, "c1 \\+ cmu"),
    ({"cc": 1.5}, "cc = 1.5"),
])
def test_bad_settings_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SepCMASettings(**kwargs)


def test_bad_fitness_is_refused():
    es = SepCMAES(np.zeros(3), SepCMASettings(popsize=4), seed=0)
    with pytest.raises(ValueError, match="expected \\(4,\\)"):
        es.tell(np.zeros(3))
    with pytest.raises(ValueError, match="not finite"):
        es.tell(np.array([0.0, np.nan, 0.0, 0.0]))
