"""The controller: layout and size of the flat vector, normc, forward pass, normaliser, policy."""

from __future__ import annotations

import numpy as np
import pytest

from coevolve.brain import Network, Normaliser, Policy, n_params
from coevolve.brain.policy import NOISE_BLOCK


@pytest.mark.parametrize(
    ("n_in", "n_out", "expected"),
    [(22, 6, 1456), (26, 6, 1656), (27, 6, 1706), (45, 12, 2912)],
)
def test_parameter_counts_match_paper(n_in: int, n_out: int, expected: int) -> None:
    assert n_params(n_in, n_out) == expected
    assert Network(n_in, n_out).n_params == expected
    params = Network(n_in, n_out).init_params(np.random.default_rng(0))
    assert params.shape == (expected,)


def test_normc_row_norms_and_zero_biases() -> None:
    net = Network(22, 6)
    w = net.unpack(net.init_params(np.random.default_rng(1)))
    np.testing.assert_allclose(np.linalg.norm(w.W1, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(w.W2, axis=1), 0.01, rtol=1e-12)
    assert not w.b_h.any() and not w.b_o.any()
    # Rows are random directions, not all the same vector.
    assert np.unique(np.round(w.W1[:, 0], 12)).size == net.hidden


def test_normc_is_a_function_of_the_generator() -> None:
    net = Network(5, 2, hidden=4)
    a = net.init_params(np.random.default_rng(7))
    b = net.init_params(np.random.default_rng(7))
    c = net.init_params(np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_flat_order_matches_reference() -> None:
    """b_h, b_o, W1 row-major by hidden unit, W2 row-major by output unit (docs/evolution.md)."""
    n, h, o = 3, 4, 2
    net = Network(n, o, hidden=h)
    p = np.zeros(net.n_params)
    w = net.unpack(p)  # views into p

    def moved(index: int) -> tuple[str, tuple[int, ...]]:
        p[:] = 0.0
        p[index] = 1.0
        hits = [(name, np.argwhere(a != 0)) for name, a in w._asdict().items()]
        ((name, where),) = [(name, idx) for name, idx in hits if idx.size]
        return name, tuple(int(i) for i in where[0])

    assert moved(0) == ("b_h", (0,))
    assert moved(h - 1) == ("b_h", (h - 1,))
    assert moved(h) == ("b_o", (0,))
    assert moved(h + o) == ("W1", (0, 0))
    assert moved(h + o + 1) == ("W1", (0, 1))  # next input of the same hidden unit
    assert moved(h + o + n) == ("W1", (1, 0))  # first input of the next hidden unit
    assert moved(h + o + n * h) == ("W2", (0, 0))
    assert moved(h + o + n * h + 1) == ("W2", (0, 1))
    assert moved(h + o + n * h + h) == ("W2", (1, 0))
    assert moved(net.n_params - 1) == ("W2", (o - 1, h - 1))


def test_pack_inverts_unpack() -> None:
    net = Network(4, 3, hidden=5)
    p = np.random.default_rng(2).standard_normal(net.n_params)
    assert np.array_equal(net.pack(net.unpack(p)), p)


def test_unpack_rejects_wrong_length() -> None:
    with pytest.raises(ValueError, match="needs 1456 parameters, got 1455"):
        Network(22, 6).unpack(np.zeros(1455))


def _hand_forward(p: np.ndarray, x: np.ndarray, n: int, h: int, o: int) -> np.ndarray:
    """The reference forward pass written out from the flat vector, loop by loop."""
    b_h, b_o = p[:h], p[h : h + o]
    w1 = p[h + o : h + o + n * h]
    w2 = p[h + o + n * h :]
    hidden = [np.tanh(b_h[j] + sum(w1[j * n + i] * x[i] for i in range(n))) for j in range(h)]
    return np.array([b_o[k] + sum(w2[k * h + j] * hidden[j] for j in range(h)) for k in range(o)])


def test_forward_equals_hand_computation() -> None:
    n, h, o = 3, 4, 2
    net = Network(n, o, hidden=h)
    p = np.random.default_rng(3).standard_normal(net.n_params)
    x = np.array([0.3, -1.2, 2.0])
    np.testing.assert_allclose(net.forward(net.unpack(p), x), _hand_forward(p, x, n, h, o))


def test_policy_step_normalises_clips_and_adds_noise() -> None:
    n, h, o = 3, 4, 2
    net = Network(n, o, hidden=h)
    p = np.random.default_rng(4).standard_normal(net.n_params)
    mean = np.array([1.0, -2.0, 0.5])
    std = np.array([0.5, 2.0, 0.1])
    policy = Policy(net, p, mean, std, noise_seed=11, action_noise_std=0.01)
    noise = np.random.Generator(np.random.PCG64(np.random.SeedSequence(11))).standard_normal(
        (1000, o)
    )
    obs = [np.array([1.5, 0.0, 9.0], dtype=np.float32), np.array([-3.0, -2.0, 0.5])]
    for t, raw in enumerate(obs):
        x = np.clip((raw.astype(np.float64) - mean) / std, -5, 5)
        expected = _hand_forward(p, x, n, h, o) + 0.01 * noise[t]
        np.testing.assert_allclose(policy(raw), expected, rtol=1e-12, atol=1e-15)
    assert policy.steps == 2


def test_observations_are_clipped_to_five_after_normalising() -> None:
    net = Network(2, 1, hidden=1)
    # One hidden unit reading input 0 with weight 1, output = hidden: y = tanh(x0).
    p = net.pack(
        net.unpack(np.zeros(net.n_params))._replace(W1=np.array([[1.0, 0.0]]), W2=np.array([[1.0]]))
    )
    policy = Policy(net, p, np.zeros(2), np.ones(2), noise_seed=0, action_noise_std=0.0)
    assert policy(np.array([100.0, 0.0]))[0] == pytest.approx(np.tanh(5.0), abs=1e-15)
    assert policy(np.array([-100.0, 0.0]))[0] == pytest.approx(np.tanh(-5.0), abs=1e-15)
    assert policy(np.array([4.0, 0.0]))[0] == pytest.approx(np.tanh(4.0), abs=1e-15)
    # Clipping acts on the normalised value: 0.4 is 4 std away, 0.6 is 6.
    policy = Policy(net, p, np.zeros(2), np.full(2, 0.1), noise_seed=0, action_noise_std=0.0)
    assert policy(np.array([0.4, 0.0]))[0] == pytest.approx(np.tanh(4.0), abs=1e-12)
    assert policy(np.array([0.6, 0.0]))[0] == pytest.approx(np.tanh(5.0), abs=1e-12)


def _episode(seed: object, steps: int = 50) -> np.ndarray:
    net = Network(22, 6)
    p = net.init_params(np.random.default_rng(0))
    policy = Policy(net, p, np.zeros(22), np.ones(22), noise_seed=seed)
    obs = np.random.default_rng(99).standard_normal((steps, 22))
    return np.array([policy(o) for o in obs])


def test_same_noise_seed_same_actions_different_seed_different() -> None:
    a = _episode((3, 7, 1))
    assert np.array_equal(a, _episode((3, 7, 1)))
    assert np.array_equal(a, _episode(np.random.SeedSequence((3, 7, 1))))
    assert not np.array_equal(a, _episode((3, 7, 2)))
    b, c = _episode(5), _episode(6)
    assert not np.array_equal(b, c)
    # The noise is the only difference, and it has the configured size.
    assert 0.002 < np.std(b - c) / np.sqrt(2) < 0.02


def test_action_noise_is_visible_in_output_std() -> None:
    net = Network(22, 6)
    policy = Policy(net, np.zeros(net.n_params), np.zeros(22), np.ones(22), noise_seed=1)
    actions = np.array([policy(np.zeros(22)) for _ in range(1000)])
    assert actions.std() == pytest.approx(0.01, rel=0.1)
    assert abs(actions.mean()) < 0.002


@pytest.mark.parametrize("max_steps", [1, NOISE_BLOCK, NOISE_BLOCK + 1, 1000])
def test_noise_drawn_block_by_block_is_the_single_draw_of_all_steps(max_steps) -> None:
    """Bit for bit the numbers of one `standard_normal((max_steps, n_out))` call, as before the
    noise was drawn a block at a time; with zero weights the output is the bias plus that noise."""
    net = Network(4, 3, hidden=5)
    p = np.zeros(net.n_params)
    p[5:8] = [0.25, -1.5, 3.0]  # output biases
    policy = Policy(net, p, np.zeros(4), np.ones(4), noise_seed=(9, 2), max_steps=max_steps)
    noise = np.random.Generator(np.random.PCG64(np.random.SeedSequence((9, 2)))).standard_normal(
        (max_steps, 3))
    expected = p[5:8] + 0.01 * noise
    got = np.array([policy(np.ones(4)) for _ in range(max_steps)])
    assert got.tobytes() == expected.tobytes()


def test_running_past_max_steps_fails_loudly() -> None:
    net = Network(2, 1, hidden=3)
    policy = Policy(net, np.zeros(net.n_params), np.zeros(2), np.ones(2), noise_seed=0, max_steps=3)
    for _ in range(3):
        policy(np.zeros(2))
    with pytest.raises(RuntimeError, match="max_steps = 3"):
        policy(np.zeros(2))


def test_policy_rejects_bad_observations() -> None:
    net = Network(3, 1, hidden=2)
    policy = Policy(net, np.zeros(net.n_params), np.zeros(3), np.ones(3), noise_seed=0)
    with pytest.raises(ValueError, match="shape"):
        policy(np.zeros(4))
    with pytest.raises(ValueError, match=r"observation at step 0\[1\] = nan"):
        policy(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"\[2\] = inf"):
        policy(np.array([0.0, 0.0, np.inf]))


def test_policy_does_not_alias_caller_params() -> None:
    net = Network(3, 2, hidden=4)
    p = np.random.default_rng(5).standard_normal(net.n_params)
    before = Policy(net, p, np.zeros(3), np.ones(3), noise_seed=0)(np.ones(3))
    policy = Policy(net, p, np.zeros(3), np.ones(3), noise_seed=0)
    p[:] = 0.0
    assert np.array_equal(policy(np.ones(3)), before)


def test_collecting_accumulates_raw_observations() -> None:
    net = Network(3, 1, hidden=2)
    mean, std = np.array([10.0, 0.0, 0.0]), np.array([2.0, 0.1, 1.0])
    obs = np.array([[1.0, 100.0, -2.0], [3.0, -50.0, 4.0]], dtype=np.float32)
    policy = Policy(net, np.zeros(net.n_params), mean, std, noise_seed=0, collect=True)
    for o in obs:
        policy(o)
    s, sq, count = policy.collected
    np.testing.assert_array_equal(s, obs.astype(np.float64).sum(axis=0))
    np.testing.assert_array_equal(sq, (obs.astype(np.float64) ** 2).sum(axis=0))
    assert count == 2.0

    quiet = Policy(net, np.zeros(net.n_params), mean, std, noise_seed=0)
    for o in obs:
        quiet(o)
    s, sq, count = quiet.collected
    assert not s.any() and not sq.any() and count == 0.0


def test_normaliser_starts_at_identity() -> None:
    mean, std = Normaliser(4).stats()
    assert np.array_equal(mean, np.zeros(4)) and np.array_equal(std, np.ones(4))


def test_normaliser_stats_on_known_data() -> None:
    data = np.array([[1.0, 1.0], [3.0, 1.0], [5.0, 1.0], [7.0, 1.0]])
    norm = Normaliser(2)
    norm.add(data[:1].sum(0), (data[:1] ** 2).sum(0), 1)
    norm.add(data[1:].sum(0), (data[1:] ** 2).sum(0), 3)
    mean, std = norm.stats()
    count = 4.01
    exp_mean = data.sum(0) / count
    exp_var = ((data**2).sum(0) + 0.01) / count - exp_mean**2
    np.testing.assert_allclose(mean, exp_mean, rtol=1e-14)
    np.testing.assert_allclose(std[0], np.sqrt(exp_var[0]), rtol=1e-12)
    assert mean[0] == pytest.approx(16 / 4.01)
    # Column 1 is constant: its variance is ~0.005 < 0.01, so it is floored at std 0.1.
    assert exp_var[1] < 0.01
    assert std[1] == pytest.approx(0.1, rel=1e-15)


def test_normaliser_merges_policy_sums_and_round_trips(tmp_path) -> None:
    net = Network(3, 1, hidden=2)
    norm = Normaliser(3)
    rng = np.random.default_rng(6)
    for _ in range(3):
        policy = Policy(net, np.zeros(net.n_params), *norm.stats(), noise_seed=1, collect=True)
        for o in rng.normal(2.0, 3.0, (200, 3)):
            policy(o)
        norm.add(*policy.collected)
    mean, std = norm.stats()
    np.testing.assert_allclose(mean, 2.0, atol=0.4)
    np.testing.assert_allclose(std, 3.0, rtol=0.15)
    np.savez(tmp_path / "norm.npz", **norm.state_dict())
    with np.load(tmp_path / "norm.npz", allow_pickle=False) as f:
        again = Normaliser.from_state(dict(f))
    for a, b in zip(again.stats(), norm.stats(), strict=True):
        assert np.array_equal(a, b)
    assert again.count == norm.count == 600.01


def test_normaliser_rejects_bad_data() -> None:
    norm = Normaliser(2)
    with pytest.raises(ValueError, match="shape"):
        norm.add(np.zeros(3), np.zeros(3), 1)
    with pytest.raises(ValueError, match=r"sum\[1\] = nan"):
        norm.add(np.array([0.0, np.nan]), np.zeros(2), 1)
    with pytest.raises(ValueError, match="lacks"):
        Normaliser.from_state({"sum": np.zeros(2)})
