"""RBM mathematics against brute-force enumeration, its updates and samplers, and its training on
real data (scikit-learn's handwritten digits)."""

import itertools

import numpy as np
import pytest
import torch
from sklearn.datasets import load_digits

from dbn3d import RBM, DBNClassifier


def _tiny_rbm(visible="bernoulli", seed=0):
    rng = np.random.default_rng(seed)
    X = (rng.random((8, 4)) > 0.5).astype(np.float32)
    rbm = RBM(3, visible=visible, epochs=0, random_state=seed, device="cpu").fit(X)
    rbm._W = torch.from_numpy(rng.normal(0, 1, (4, 3)).astype(np.float32))
    rbm._b = torch.from_numpy(rng.normal(0, 1, 4).astype(np.float32))
    rbm._c = torch.from_numpy(rng.normal(0, 1, 3).astype(np.float32))
    rbm._sync()
    return rbm, rbm.components_.T.astype(np.float64), rbm.intercept_visible_.astype(np.float64), \
        rbm.intercept_hidden_.astype(np.float64)


def _energy(v, h, W, b, c, visible):
    visible_term = 0.5 * ((v - b) ** 2).sum() if visible == "gaussian" else -(b @ v)
    return visible_term - c @ h - v @ W @ h


HIDDEN_STATES = np.array(list(itertools.product([0, 1], repeat=3)), dtype=np.float64)
VISIBLE_STATES = np.array(list(itertools.product([0, 1], repeat=4)), dtype=np.float64)


@pytest.mark.parametrize("visible", ["bernoulli", "gaussian"])
def test_free_energy_equals_brute_force_sum_over_hidden_states(visible):
    rbm, W, b, c = _tiny_rbm(visible)
    V = VISIBLE_STATES if visible == "bernoulli" else np.random.default_rng(1).normal(size=(10, 4))
    expected = [-np.log(sum(np.exp(-_energy(v, h, W, b, c, visible)) for h in HIDDEN_STATES)) for v in V]
    # Gaussian RBMs standardise their input: feed it in already standardised units
    rbm.mean_[:] = 0
    rbm.scale_[:] = 1
    np.testing.assert_allclose(rbm.free_energy(V.astype(np.float32)), expected, rtol=1e-5, atol=1e-5)


def test_hidden_conditionals_equal_brute_force_marginals():
    rbm, W, b, c = _tiny_rbm()
    for v in VISIBLE_STATES:
        weights = np.array([np.exp(-_energy(v, h, W, b, c, "bernoulli")) for h in HIDDEN_STATES])
        marginal = (weights[:, None] * HIDDEN_STATES).sum(0) / weights.sum()
        np.testing.assert_allclose(rbm.transform(v[None].astype(np.float32))[0], marginal, rtol=1e-5)


def test_cd_update_points_along_the_exact_likelihood_gradient():
    rbm, W, b, c = _tiny_rbm(seed=3)
    data = VISIBLE_STATES[[1, 6, 9, 14]]
    # exact gradient of the mean log-likelihood: E_data[v p(h|v)] - E_model[v h]
    p_h = 1 / (1 + np.exp(-(data @ W + c)))
    joint = np.array([[np.exp(-_energy(v, h, W, b, c, "bernoulli")) for h in HIDDEN_STATES] for v in VISIBLE_STATES])
    joint /= joint.sum()
    model = np.einsum("vh,vi,hj->ij", joint, VISIBLE_STATES, HIDDEN_STATES)
    exact = data.T @ p_h / len(data) - model
    rbm.momentum, rbm.l2 = 0.0, 0.0
    rbm._reset_training_state()
    before = rbm._W.clone()
    batch = torch.from_numpy(np.repeat(data, 2000, axis=0).astype(np.float32))
    rbm._cd_step(batch, 1.0)
    step = (rbm._W - before).numpy().astype(np.float64)
    cosine = (step * exact).sum() / np.linalg.norm(step) / np.linalg.norm(exact)
    assert cosine > 0.7


@pytest.mark.parametrize(("init_scale", "expected"), [(0.01, 0.01), ("glorot", np.sqrt(2.0 / (300 + 200)))])
def test_rbm_weights_start_at_the_scale_asked_for(init_scale, expected):
    X = np.random.default_rng(0).random((10, 300)).astype(np.float32)
    rbm = RBM(200, init_scale=init_scale, epochs=0, random_state=0, device="cpu").fit(X)
    assert np.std(rbm.components_) == pytest.approx(expected, rel=0.02)
    with pytest.raises(ValueError, match="init_scale"):
        RBM(4, init_scale=-1.0, epochs=0).fit(X)


def test_momentum_and_weight_decay_follow_the_textbook_velocity_update():
    # the step keeps W_{t-2} instead of a velocity; it must equal v_t = m v_{t-1} + lr (G_t / n
    # - l2 W_{t-1}), W_t = W_{t-1} + v_t, here with mean-field "samples" so both sides are exact
    rng = np.random.default_rng(1)
    X = rng.random((16, 5)).astype(np.float32)
    rbm = RBM(4, momentum=0.7, l2=0.01, epochs=0, random_state=0, device="cpu").fit(X)
    rbm._sampler.sample = lambda p, out: out.copy_(p)
    W, b, c = (t.numpy().astype(np.float64).copy() for t in (rbm._W, rbm._b, rbm._c))
    vw, vb, vc = np.zeros_like(W), np.zeros_like(b), np.zeros_like(c)
    lr, n = 0.1, len(X)

    def sigmoid(x):
        return 1 / (1 + np.exp(-x))
    for _ in range(5):
        rbm._cd_step(torch.from_numpy(X), lr)
        h0 = sigmoid(X @ W + c)
        v1 = sigmoid(h0 @ W.T + b)
        h1 = sigmoid(v1 @ W + c)
        vw = 0.7 * vw + lr * ((X.T @ h0 - v1.T @ h1) / n - 0.01 * W)
        vb = 0.7 * vb + lr * (X - v1).mean(0)
        vc = 0.7 * vc + lr * (h0 - h1).mean(0)
        W, b, c = W + vw, b + vb, c + vc
    np.testing.assert_allclose(rbm._W.numpy(), W, atol=1e-6)
    np.testing.assert_allclose(rbm._b.numpy(), b, atol=1e-6)
    np.testing.assert_allclose(rbm._c.numpy(), c, atol=1e-6)


def test_bernoulli_sampler_draws_at_the_given_rates_reproducibly():
    from dbn3d.learn._sampling import BernoulliSampler

    p = torch.tensor([0.0, 0.1, 0.5, 0.9, 1.0]).repeat(40000, 1)  # 40,000 draws per rate
    draws = BernoulliSampler(12345, torch.Generator()).sample(p, torch.empty_like(p))
    rates = draws.mean(0).numpy()
    assert rates[0] == 0.0 and rates[4] == 1.0
    # 5 binomial standard deviations at n = 40,000
    np.testing.assert_allclose(rates[1:4], [0.1, 0.5, 0.9], atol=5 * np.sqrt(0.25 / 40000))
    # neighbouring columns are not correlated (the counter runs along the rows)
    a, b = draws[:, 2].numpy(), draws[:, 3].numpy()
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.02
    again = BernoulliSampler(12345, torch.Generator()).sample(p, torch.empty_like(p))
    assert torch.equal(draws, again)
    other = BernoulliSampler(54321, torch.Generator()).sample(p, torch.empty_like(p))
    assert not torch.equal(draws, other)


def test_fit_leaves_the_callers_array_untouched_and_accepts_read_only_arrays():
    # inputs that need no scaling are used in place (no copy): training must never write to them
    X = (load_digits().data[:300] / 16).astype(np.float32)
    y = load_digits().target[:300]
    before = X.copy()
    RBM(16, epochs=2, random_state=0).fit(X)
    DBNClassifier((16,), epochs=2, pretrain_epochs=1, standardize=False, visible="bernoulli",
                  random_state=0).fit(X, y)
    np.testing.assert_array_equal(X, before)
    X.flags.writeable = False
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. torch's "non-writable array" warning
        RBM(16, epochs=1, random_state=0).fit(X)


def test_rbm_training_lowers_reconstruction_error_on_real_digits():
    X = load_digits().data / 16
    rbm = RBM(64, epochs=10, learning_rate=0.05, random_state=0)
    before = RBM(64, epochs=0, random_state=0).fit(X).reconstruction_error(X)
    after = rbm.fit(X).reconstruction_error(X)
    assert after < 0.5 * before
    assert rbm.transform(X).shape == (len(X), 64)
    assert np.isfinite(RBM(16, hidden="relu", visible="gaussian", epochs=2, random_state=0).fit(X).score_samples(X)).all()


def test_a_diverging_rbm_raises_with_its_learning_rate():
    from dbn3d.learn import TrainingDivergedError

    X = np.random.default_rng(0).normal(0, 1, (256, 32)).astype(np.float32)
    with pytest.raises(TrainingDivergedError, match="RBM diverged at epoch .*learning rate 10\\)"):
        RBM(64, visible="gaussian", learning_rate=10.0, epochs=5, random_state=0, device="cpu").fit(X)
