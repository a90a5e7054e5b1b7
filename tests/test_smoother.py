"""Backward simulation against the exact answer: Kalman / RTS on linear-Gaussian models."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from kfstudio.track.smoother import leaves_first, smooth


class GaussianTree:
    """x_c = x_parent + mu_c + N(0, s^2 I); y_k = x_k + N(0, g^2 I); flat root prior."""

    def __init__(self, parents, mu, s, y, g, spread=2.0):
        self.parents, self.mu, self.s, self.y, self.g = parents, mu, s, y, g
        self.spread = spread

    def propose(self, k, n, rng):
        sd = self.spread * self.g
        x = self.y[k] + sd * rng.standard_normal((n, 2))
        pdf = multivariate_normal(self.y[k], sd**2 * np.eye(2))
        return x, [(1.0, pdf.logpdf)]

    def log_local(self, k, x):
        return -0.5 * np.sum((x - self.y[k]) ** 2, axis=1) / self.g**2

    def log_link(self, c, xp, xc):
        d = xc[None, :, :] - xp[:, None, :] - self.mu[c]
        return -0.5 * np.sum(d**2, axis=2) / self.s[c] ** 2 - np.log(2 * np.pi * self.s[c] ** 2)

    def sample_parent(self, c, xc, rng):
        return xc - self.mu[c] - self.s[c] * rng.standard_normal(xc.shape)


def exact_posterior(parents, mu, s, y, g):
    """The joint Gaussian posterior's mean and marginal variances (one coordinate).

    Information form: the flat root prior and the links and observations are all
    quadratic, so the precision matrix is assembled term by term and inverted."""
    k = len(parents)
    lam = np.zeros((k, k))
    eta = np.zeros(k)
    for i in range(k):
        lam[i, i] += 1 / g**2
        eta[i] += y[i] / g**2
        p = parents[i]
        if p >= 0:
            w = 1 / s[i] ** 2
            lam[i, i] += w
            lam[p, p] += w
            lam[i, p] -= w
            lam[p, i] -= w
            eta[i] += w * mu[i]
            eta[p] -= w * mu[i]
    cov = np.linalg.inv(lam)
    return cov @ eta, np.diag(cov)


def rts_chain(mu, s, y, g):
    """Kalman filter + Rauch-Tung-Striebel smoother on a chain (one coordinate)."""
    k = len(y)
    m_f, p_f = np.zeros(k), np.zeros(k)
    m_pred, p_pred = 0.0, 1e12  # diffuse start
    for t in range(k):
        if t > 0:
            m_pred, p_pred = m_f[t - 1] + mu[t], p_f[t - 1] + s[t] ** 2
        gain = p_pred / (p_pred + g**2)
        m_f[t], p_f[t] = m_pred + gain * (y[t] - m_pred), p_pred * g**2 / (p_pred + g**2)
    m_s, p_s = m_f.copy(), p_f.copy()
    for t in range(k - 2, -1, -1):
        p_next = p_f[t] + s[t + 1] ** 2
        c = p_f[t] / p_next
        m_s[t] = m_f[t] + c * (m_s[t + 1] - (m_f[t] + mu[t + 1]))
        p_s[t] = p_f[t] + c**2 * (p_s[t + 1] - p_next)
    return m_s, p_s


def run(parents, seed, particles=1500, draws=3000):
    rng = np.random.default_rng(seed)
    k = len(parents)
    mu = rng.normal(0, 5, (k, 2))
    s = rng.uniform(0.5, 2.0, k)
    g = 1.5
    truth = np.zeros((k, 2))
    for i in range(k):
        if parents[i] >= 0:
            truth[i] = truth[parents[i]] + mu[i] + s[i] * rng.standard_normal(2)
    y = truth + g * rng.standard_normal((k, 2))
    model = GaussianTree(parents, mu, s, y, g)
    mean, spread = smooth(model, np.asarray(parents), range(k), particles=particles,
                          draws=draws, share=0.3, rng=np.random.default_rng(seed + 1))
    return mu, s, y, g, mean, spread


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_backward_simulation_matches_rts_on_a_chain(seed):
    parents = [-1, 0, 1, 2, 3, 4]
    mu, s, y, g, mean, spread = run(parents, seed)
    for c in (0, 1):
        m_rts, p_rts = rts_chain(mu[:, c], s, y[:, c], g)
        m_info, p_info = exact_posterior(parents, mu[:, c], s, y[:, c], g)
        np.testing.assert_allclose(m_rts, m_info, atol=1e-6)
        np.testing.assert_allclose(p_rts, p_info, rtol=1e-6)
        got_m = np.array([mean[k][c] for k in range(len(parents))])
        got_v = np.array([spread[k][c] ** 2 for k in range(len(parents))])
        # tolerances (Monte Carlo error at 1500 particles is up to 0.15 sd): 0.2 sd on the
        # means, 30% on the variances
        assert np.all(np.abs(got_m - m_rts) <= 0.2 * np.sqrt(p_rts)), (got_m, m_rts)
        assert np.all(np.abs(got_v / p_rts - 1) <= 0.3), (got_v, p_rts)


@pytest.mark.parametrize("seed", [3, 4])
def test_backward_simulation_is_exact_on_the_skeleton_tree(seed):
    # the upper body's shape: a root with a leaf and two chains of three
    parents = [1, -1, 1, 1, 2, 3, 4, 5]
    mu, s, y, g, mean, spread = run(parents, seed)
    for c in (0, 1):
        m_ex, p_ex = exact_posterior(parents, mu[:, c], s, y[:, c], g)
        got_m = np.array([mean[k][c] for k in range(len(parents))])
        got_v = np.array([spread[k][c] ** 2 for k in range(len(parents))])
        assert np.all(np.abs(got_m - m_ex) <= 0.2 * np.sqrt(p_ex)), (got_m, m_ex)
        assert np.all(np.abs(got_v / p_ex - 1) <= 0.3), (got_v, p_ex)


def test_the_smoother_is_reproducible_for_a_seed():
    a = run([-1, 0, 1], 5, particles=100, draws=50)[4]
    b = run([-1, 0, 1], 5, particles=100, draws=50)[4]
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_leaves_come_before_their_parents():
    parents = np.array([1, -1, 1, 1, 2, 3, 4, 5])
    order = leaves_first(parents, range(8))
    assert sorted(order) == list(range(8))
    for k in range(8):
        if parents[k] >= 0:
            assert order.index(k) < order.index(parents[k])


@pytest.mark.parametrize("seed", range(5))
def test_link_kernels_equal_the_numpy_density(seed):
    from scipy.special import logsumexp

    from kfstudio.track._chain_kernel import link_message, log_link_matrix
    from kfstudio.track.chain import log_link_reference

    rng = np.random.default_rng(seed)
    xp = rng.normal(50, 30, (int(rng.integers(1, 200)), 2))
    xc = rng.normal(60, 30, (int(rng.integers(1, 200)), 2))
    xc[0] = xp[0]  # a zero-length link hits the length floor
    args = (float(rng.uniform(5, 40)), float(rng.uniform(-3.5, 3.5)),
            float(rng.uniform(0.5, 8)), float(rng.uniform(0.1, 1.0)))
    ref = log_link_reference(xp, xc, *args)
    np.testing.assert_allclose(log_link_matrix(xp, xc, *args), ref, rtol=1e-12, atol=1e-9)
    logw = rng.normal(0, 3, len(xc))
    logw[rng.random(len(xc)) < 0.3] = -np.inf
    want = logsumexp(ref + logw[None, :], axis=1)
    np.testing.assert_allclose(link_message(xp, xc, logw, *args), want, rtol=1e-12, atol=1e-9)
    none = np.full(len(xc), -np.inf)
    assert np.all(link_message(xp, xc, none, *args) == -np.inf)


@pytest.mark.parametrize("seed", range(5))
def test_fused_backward_draw_equals_the_numpy_draw(seed):
    # the numpy path of backward_draws, written out: normalise each row, cumulative sum,
    # invert at u x its total
    from kfstudio.track._chain_kernel import draw_children
    from kfstudio.track.chain import log_link_reference
    from kfstudio.track.smoother import logsumexp

    rng = np.random.default_rng(100 + seed)
    xp = rng.normal(50, 30, (int(rng.integers(1, 120)), 2))
    xc = rng.normal(60, 30, (int(rng.integers(2, 200)), 2))
    args = (float(rng.uniform(5, 40)), float(rng.uniform(-3.5, 3.5)),
            float(rng.uniform(0.5, 8)), float(rng.uniform(0.1, 1.0)))
    logw = rng.normal(0, 3, len(xc))
    logw[rng.random(len(xc)) < 0.3] = -np.inf
    u = rng.random(len(xp))
    logp = log_link_reference(xp, xc, *args) + logw[None, :]
    logp -= logsumexp(logp, axis=1, keepdims=True)
    cdf = np.cumsum(np.exp(logp), axis=1)
    want = np.minimum((cdf < u[:, None] * cdf[:, -1:]).sum(axis=1), len(xc) - 1)
    got = draw_children(xp, xc, logw, u, *args)
    # equal wherever u is not within rounding of a step of the cumulative sum
    clear = np.abs(cdf / cdf[:, -1:] - u[:, None]).min(axis=1) > 1e-9
    assert clear.mean() > 0.9
    np.testing.assert_array_equal(got[clear], want[clear])
    # every term -inf: the first particle, as the numpy path gives
    none = np.full(len(xc), -np.inf)
    assert np.all(draw_children(xp, xc, none, u, *args) == 0)


@pytest.mark.parametrize("seed", range(5))
def test_kept_running_sums_give_the_messages_and_draws_of_the_fused_kernels(seed):
    """link_message_cdf's messages are link_message's, and drawing from its running sums at
    some of its parent particles gives draw_children's draws at their positions, exactly
    (rows with every term -inf included)."""
    from kfstudio.track._chain_kernel import (
        draw_children,
        draw_from_cdf,
        link_message,
        link_message_cdf,
    )

    rng = np.random.default_rng(200 + seed)
    xp = rng.normal(50, 30, (int(rng.integers(1, 150)), 2))
    xc = rng.normal(60, 30, (int(rng.integers(1, 150)), 2))
    xc[0] = xp[0]
    args = (float(rng.uniform(5, 40)), float(rng.uniform(-3.5, 3.5)),
            float(rng.uniform(0.5, 8)), float(rng.uniform(0.1, 1.0)))
    for logw in (rng.normal(0, 3, len(xc)), np.full(len(xc), -np.inf)):
        logw[rng.random(len(xc)) < 0.3] = -np.inf
        msg, cdf = link_message_cdf(xp, xc, logw, *args)
        np.testing.assert_array_equal(msg, link_message(xp, xc, logw, *args))
        parent = rng.integers(0, len(xp), 200)
        u = rng.random(200)
        np.testing.assert_array_equal(draw_from_cdf(cdf, parent, u),
                                      draw_children(xp[parent], xc, logw, u, *args))
    assert draw_from_cdf(np.zeros((3, 0)), np.array([0, 2]), np.ones(2)).tolist() == [0, 0]


def test_the_chain_draws_from_its_kept_sums_as_from_the_link_density(monkeypatch):
    """The chain pass with the backward draws from the filter's kept running sums equals it
    with the draws computed afresh (draw_given_parent), to the bit."""
    from kfstudio.model import Skeleton
    from kfstudio.track import chain as C
    from kfstudio.track.config import LocaliseConfig
    from kfstudio.track.keyframes import make_keyframe

    rng = np.random.default_rng(7)
    sk = Skeleton.person()
    image = rng.integers(0, 256, (240, 200, 3), dtype=np.uint8)
    joints = np.column_stack([rng.uniform(40, 160, (len(sk.joints), 2)),
                              np.ones(len(sk.joints))])
    k = make_keyframe(image, joints, (20, 10, 180, 230), name="k", half="upper", skeleton=sk)
    observed = np.column_stack([joints[:, :2] + rng.normal(0, 6, (len(joints), 2)),
                                np.ones((len(joints), 2))])

    def run():
        return C.refine_joints(image, k, sk, sk.upper, observed, k.box, LocaliseConfig(),
                               colour=True, rng=np.random.default_rng(3))

    kept = run()
    monkeypatch.delattr(C.SkeletonChain, "draw_from_message")
    np.testing.assert_array_equal(kept, run())


@pytest.mark.parametrize("seed", range(3))
def test_patch_cost_kernel_equals_numpy(seed):
    from kfstudio.track._chain_kernel import patch_costs
    from kfstudio.track.chain import patch_cost_reference

    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)
    x = rng.uniform(-10, 70, (150, 2))  # some patches reach over the border (clamped)
    x[:5] = np.round(x[:5]) + 0.5  # exact halves round to even, as np.rint does
    want = rng.integers(0, 256, (9, 9, 3)).astype(np.float32) / np.float32(255.0)
    np.testing.assert_allclose(patch_costs(image, x, want),
                               patch_cost_reference(image, x, want), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("shape, axis, keep", [((7,), None, False), ((5, 9), 1, True),
                                               ((5, 9), 0, False), ((3, 4), 1, False)])
def test_logsumexp_equals_scipy(shape, axis, keep):
    from scipy.special import logsumexp as reference

    from kfstudio.track.smoother import logsumexp

    rng = np.random.default_rng(len(shape) + (axis or 0))
    a = rng.normal(0, 50, shape)
    a[rng.random(shape) < 0.3] = -np.inf
    a.reshape(-1)[:shape[-1]] = -np.inf  # a row (or the start) with nothing but -inf
    np.testing.assert_allclose(logsumexp(a, axis=axis, keepdims=keep),
                               reference(a, axis=axis, keepdims=keep))
