"""OpenAI-ES: fitness shaping, mirrored sampling, the exact Adam step, decay, resume, progress."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coevolve.evolution.es import (
    PURPOSE_ES,
    ESSettings,
    OpenAIES,
    centred_ranks,
    mirrored_weights,
)

ALPHA, BETA1, BETA2, EPS_ADAM, DECAY = 0.01, 0.9, 0.999, 1e-8, 0.005


def _noise(seed: int, generation: int, pairs: int, p: int) -> np.ndarray:
    """ε of one generation, drawn as the brief prescribes (independently of es.py)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, generation, PURPOSE_ES]))
    return rng.standard_normal((pairs, p))


def test_centred_ranks_hand_computed_with_ties() -> None:
    # Ascending, lower index first among equals: idx1 (1.0) < idx3 (1.0) < idx2 < idx0 < idx4.
    u = centred_ranks(np.array([3.0, 1.0, 2.0, 1.0, 5.0]))
    np.testing.assert_array_equal(u, [0.25, -0.5, 0.0, -0.25, 0.5])
    np.testing.assert_allclose(centred_ranks(np.full(4, 7.0)), [-0.5, -1 / 6, 1 / 6, 0.5])


def _reference_ranks(fitness: np.ndarray) -> np.ndarray:
    """utils.ascendent_sort: repeated selection of the minimum with a strict "<"."""
    f = list(fitness)
    ranks = np.empty(len(f))
    for rank in range(len(f)):
        best = 0
        for i in range(1, len(f)):
            if f[i] < f[best]:
                best = i
        ranks[best] = rank
        f[best] = 999999999999.0
    return ranks


def test_centred_ranks_follow_the_reference_sort_on_many_ties() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        f = rng.integers(0, 4, 40).astype(np.float64)
        np.testing.assert_array_equal(centred_ranks(f), _reference_ranks(f) / 39 - 0.5)


def test_centred_ranks_of_forty_are_evenly_spaced() -> None:
    f = np.random.default_rng(0).standard_normal(40)
    u = centred_ranks(f)
    assert u[np.argmin(f)] == -0.5 and u[np.argmax(f)] == 0.5
    np.testing.assert_allclose(np.sort(u), np.arange(40) / 39 - 0.5)
    assert np.array_equal(np.argsort(u), np.argsort(f))


def test_mirrored_weights() -> None:
    np.testing.assert_allclose(mirrored_weights(np.array([0.5, -0.5, 0.1, 0.2])), [1.0, -0.1])
    with pytest.raises(ValueError, match="even-length"):
        mirrored_weights(np.zeros(3))


def test_ask_is_mirrored_and_drawn_from_the_generation_seed() -> None:
    theta = np.linspace(-1.0, 1.0, 7)
    es = OpenAIES(theta, seed=12, pairs=3, sigma=0.05)
    cand = es.ask()
    assert cand.shape == (6, 7)
    np.testing.assert_allclose(cand[0::2] + cand[1::2], np.tile(2 * theta, (3, 1)), atol=1e-14)
    np.testing.assert_allclose(cand[0::2] - theta, 0.05 * _noise(12, 0, 3, 7), rtol=1e-12)
    assert np.array_equal(es.ask(), cand)  # asking again does not draw again
    es.tell(np.arange(6.0))
    np.testing.assert_allclose(es.ask()[0::2] - es.centroid, 0.05 * _noise(12, 1, 3, 7))


def _adam_step(h: np.ndarray, m: np.ndarray, v: np.ndarray, t: int) -> tuple[np.ndarray, ...]:
    """Adam as docs/evolution.md writes it, returns (Δθ, m, v)."""
    a = ALPHA * math.sqrt(1 - BETA2**t) / (1 - BETA1**t)
    m = BETA1 * m + (1 - BETA1) * h
    v = BETA2 * v + (1 - BETA2) * h * h
    return -a * m / (np.sqrt(v) + EPS_ADAM), m, v


def test_single_step_by_hand_l1_versus_l2() -> None:
    """P = 2, one pair, fitness [1, 0]: u = [0.5, -0.5], w = 1, g = ε/2.

    θ0 = 1000·g: the L2 term 0.005·θ = 5g beats the gradient (h = 4g, θ shrinks by ~α per
    coordinate) while the L1 term 0.005·sign(θ) is smaller than |g| (h = −g + 0.005·sign g, θ
    grows by ~α): same gradient, opposite moves.
    """
    seed = 3
    eps = _noise(seed, 0, 1, 2)[0]
    g = eps / 2
    assert np.all(np.abs(g) > DECAY)  # the premise of the L1 half
    theta0 = 1000 * g
    results = {}
    for decay in ("l1", "l2"):
        es = OpenAIES(theta0, seed=seed, pairs=1, decay=decay)
        es.tell(np.array([1.0, 0.0]))
        results[decay] = es.centroid
        assert es.generation == 1

    h_l2 = -g + DECAY * theta0
    h_l1 = -g + DECAY * np.sign(theta0)
    np.testing.assert_allclose(h_l2, 4 * g, rtol=1e-12)
    d_l2, _, _ = _adam_step(h_l2, np.zeros(2), np.zeros(2), 1)
    d_l1, _, _ = _adam_step(h_l1, np.zeros(2), np.zeros(2), 1)
    np.testing.assert_allclose(results["l2"], theta0 + d_l2, rtol=1e-15)
    np.testing.assert_allclose(results["l1"], theta0 + d_l1, rtol=1e-15)
    # At t = 1 Adam moves every coordinate by α·sign(h) (up to ε_adam).
    np.testing.assert_allclose(results["l2"] - theta0, -ALPHA * np.sign(g), atol=1e-6)
    np.testing.assert_allclose(results["l1"] - theta0, +ALPHA * np.sign(g), atol=1e-6)


def test_two_steps_by_hand_bias_correction() -> None:
    seed, p = 8, 3
    theta0 = np.array([0.4, -0.2, 0.0])
    for decay in ("l1", "l2"):
        es = OpenAIES(theta0, seed=seed, pairs=2, decay=decay)
        fitness = [np.array([1.0, 4.0, 3.0, 2.0]), np.array([2.0, 2.0, 5.0, -1.0])]
        theta, m, v = theta0.copy(), np.zeros(p), np.zeros(p)
        for t, f in enumerate(fitness, start=1):
            # Hand-computed ranks: [0, 3, 2, 1] then (tie, lower index first) [1, 2, 3, 0].
            ranks = [np.array([0, 3, 2, 1]), np.array([1, 2, 3, 0])][t - 1]
            u = ranks / 3 - 0.5
            w = u[0::2] - u[1::2]
            g = (w[:, None] * _noise(seed, t - 1, 2, p)).sum(0) / 4
            penalty = theta if decay == "l2" else np.sign(theta)
            step, m, v = _adam_step(-g + DECAY * penalty, m, v, t)
            theta = theta + step
            es.tell(f)
            np.testing.assert_allclose(es.centroid, theta, rtol=1e-13, atol=1e-16)
        assert es.generation == 2


def test_l1_and_l2_agree_where_theta_is_zero() -> None:
    """Zero genes (e.g. the default body) feel neither decay at the first step."""
    x0 = np.zeros(5)
    out = []
    for decay in ("l1", "l2"):
        es = OpenAIES(x0, seed=4, pairs=2, decay=decay)
        es.tell(np.array([0.3, 0.1, 0.2, 0.4]))
        out.append(es.centroid)
    assert np.array_equal(out[0], out[1])
    x0 = np.full(5, 0.5)
    moved = [
        OpenAIES(x0, seed=4, pairs=2, decay=d, weight_decay=w)
        for d, w in (("l1", 0.005), ("l2", 0.005), ("l1", 0.0), ("l2", 0.0))
    ]
    for es in moved:
        es.tell(np.array([0.3, 0.1, 0.2, 0.4]))
        es.tell(np.array([0.3, 0.1, 0.2, 0.4]))
    assert not np.array_equal(moved[0].centroid, moved[1].centroid)
    assert np.array_equal(moved[2].centroid, moved[3].centroid)


def _drive(es: OpenAIES, generations: int) -> list[np.ndarray]:
    """A deterministic fitness; returns every generation's candidates and final centroid."""
    seen = []
    for _ in range(generations):
        cand = es.ask()
        seen.append(cand)
        es.tell(-np.abs(cand - 0.3).sum(axis=1))
    seen.append(es.centroid)
    return seen


def test_same_seed_same_run_different_seed_different() -> None:
    x0 = np.random.default_rng(1).standard_normal(30)
    a = _drive(OpenAIES(x0, seed=5, pairs=4), 6)
    b = _drive(OpenAIES(x0, seed=5, pairs=4), 6)
    c = _drive(OpenAIES(x0, seed=6, pairs=4), 6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[-1], c[-1])


def test_state_dict_round_trip_resumes_bit_identically(tmp_path) -> None:
    x0 = np.random.default_rng(2).standard_normal(20)
    straight = OpenAIES(x0, seed=9, pairs=3)
    _drive(straight, 5)
    np.savez(tmp_path / "es.npz", **straight.state_dict())
    tail = _drive(straight, 5)

    resumed = OpenAIES(x0, seed=9, pairs=3)
    with np.load(tmp_path / "es.npz", allow_pickle=False) as f:
        resumed.load_state_dict(dict(f))
    assert resumed.generation == 5
    assert all(np.array_equal(x, y) for x, y in zip(tail, _drive(resumed, 5), strict=True))
    assert np.array_equal(resumed.state_dict()["v"], straight.state_dict()["v"])

    other = OpenAIES(x0, seed=10, pairs=3)
    with pytest.raises(ValueError, match="seed"):
        other.load_state_dict(straight.state_dict())
    with pytest.raises(ValueError, match="shape"):
        OpenAIES(np.zeros(3), seed=9).load_state_dict(straight.state_dict())


@pytest.mark.parametrize(
    ("fitness", "message"),
    [
        (np.zeros(39), r"shape \(39,\), expected \(40,\)"),
        (np.zeros((40, 1)), r"shape \(40, 1\)"),
        (np.r_[np.zeros(7), np.nan, np.zeros(32)], r"fitness\[7\] = nan"),
        (np.r_[np.zeros(39), -np.inf], r"fitness\[39\] = -inf"),
    ],
)
def test_bad_fitness_is_rejected(fitness: np.ndarray, message: str) -> None:
    es = OpenAIES(np.zeros(4), seed=0)
    with pytest.raises(ValueError, match=message):
        es.tell(fitness)
    assert es.generation == 0 and np.array_equal(es.centroid, np.zeros(4))


def test_bad_settings_are_rejected() -> None:
    with pytest.raises(ValueError, match="decay"):
        OpenAIES(np.zeros(2), seed=0, decay="l3")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="sigma"):
        ESSettings(sigma=0.0)
    with pytest.raises(ValueError, match="seed"):
        OpenAIES(np.zeros(2), seed=-1)
    with pytest.raises(ValueError, match=r"x0\[1\] = nan"):
        OpenAIES(np.array([0.0, np.nan]), seed=0)
    assert ESSettings().population == 40


def test_progress_on_a_sphere() -> None:
    """Default settings (paper's numbers, L1 decay) approach the optimum of −‖x − x*‖² in 100-D.

    From distance 10 the run reaches ~0.15 after 300 generations on every seed tried, so the
    threshold (10 % of the start) has a wide margin; a wrong sign or scale would diverge or stall.
    """
    rng = np.random.default_rng(1000)
    target = rng.uniform(-1.0, 1.0, 100)
    direction = rng.standard_normal(100)
    x0 = target + 10.0 * direction / np.linalg.norm(direction)
    es = OpenAIES(x0, seed=0)
    for _ in range(300):
        cand = es.ask()
        es.tell(-((cand - target) ** 2).sum(axis=1))
    assert np.linalg.norm(es.centroid - target) < 0.1 * np.linalg.norm(x0 - target)


def test_a_mask_freezes_its_coordinates_and_leaves_the_rest_as_without_it():
    """Masked-out coordinates are not perturbed and keep their value and Adam moments; the
    others move exactly as they would with every coordinate evolving."""
    from coevolve.evolution.es import OpenAIES

    x0 = np.linspace(-1.0, 1.0, 8)
    mask = np.array([True] * 5 + [False] * 3)
    free, masked = OpenAIES(x0, seed=3), OpenAIES(x0, seed=3)
    masked.set_mask(mask)
    for _ in range(3):
        cand_free, cand_masked = free.ask(), masked.ask()
        assert np.array_equal(cand_masked[:, ~mask], np.broadcast_to(
            masked.centroid[~mask], (masked.population, 3)))
        assert np.array_equal(cand_masked[:, mask], cand_free[:, mask])
        fitness = -np.sum(cand_free[:, :5] ** 2, axis=1)
        free.tell(fitness)
        masked.tell(fitness)
    assert np.array_equal(masked.centroid[~mask], x0[~mask])
    assert np.array_equal(masked.centroid[mask], free.centroid[mask])
    assert not np.array_equal(masked.centroid[mask], x0[mask])
    state = masked.state_dict()
    assert not state["m"][~mask].any() and not state["v"][~mask].any()
    with pytest.raises(ValueError, match=r"mask has shape \(3,\), expected \(8,\)"):
        masked.set_mask(np.ones(3, bool))
