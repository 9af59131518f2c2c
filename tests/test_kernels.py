"""Kernels of SV-MPC (Lambert et al. 2020, sec. 5) and SVGD (Liu & Wang 2016)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import kernels


def _np_median_bandwidth(points):
    points = np.asarray(points, np.float64).reshape(points.shape[0], -1)
    m = points.shape[0]
    dists = [
        np.linalg.norm(points[i] - points[j]) for i in range(m) for j in range(i + 1, m)
    ]
    return np.median(dists) ** 2 / math.log(m)


@pytest.mark.parametrize("num", [2, 7, 8])
def test_median_bandwidth_matches_numpy(num):
    points = jax.random.normal(jax.random.key(num), (num, 5, 2))
    got = kernels.bandwidth(points, "rbf")
    # float32 distances against a float64 reference: relative 1e-5.
    np.testing.assert_allclose(got, _np_median_bandwidth(np.asarray(points)), rtol=1e-5)


def _np_cliques(horizon, kernel):
    # Eq. (21) on the chain of time steps: vertices {t}, edges {t, t + 1}.
    vertices = [(t,) for t in range(horizon)]
    if kernel == "per_step":
        return vertices
    return vertices + [(t, t + 1) for t in range(horizon - 1)]


def _np_clique_bandwidths(points, kernel):
    points = np.asarray(points, np.float64)
    cliques = _np_cliques(points.shape[1], kernel)
    return np.array([_np_median_bandwidth(points[:, list(c)]) for c in cliques])


@pytest.mark.parametrize("kernel", ["time_factorised", "per_step"])
# (m, H, nu): H = 2 is the shortest chain with an edge; nu = 1 a scalar control.
@pytest.mark.parametrize("shape", [(6, 4, 2), (6, 2, 1), (5, 2, 3), (5, 3, 1)])
def test_clique_bandwidths_match_numpy(kernel, shape):
    points = jax.random.normal(jax.random.key(1), shape)
    horizon = shape[1]
    got = kernels.bandwidth(points, kernel)
    assert got.shape == (
        (2 * horizon - 1,) if kernel == "time_factorised" else (horizon,)
    )
    np.testing.assert_allclose(got, _np_clique_bandwidths(points, kernel), rtol=1e-5)


@pytest.mark.parametrize("horizon, nu", [(5, 2), (2, 1), (2, 3)])
def test_eq21_against_a_direct_sum_over_vertices_and_edges(horizon, nu):
    # k(x, y) = [sum_{d in V} k(x_d, y_d) + sum_{(d,t) in E} k(x_(d,t), y_(d,t))] / |V + E|
    # with one RBF per clique, written with explicit loops over V and E.
    x, y = np.asarray(
        jax.random.normal(jax.random.key(5), (2, horizon, nu)), np.float64
    )
    y = x + 0.4 * (y - x)  # near enough that every clique's term counts
    h_v = 0.3 + np.arange(horizon) / 10.0
    h_e = 1.1 + np.arange(horizon - 1) / 7.0
    total = 0.0
    for d in range(horizon):
        total += math.exp(-np.sum((x[d] - y[d]) ** 2) / h_v[d])
    for d in range(horizon - 1):
        xe = np.concatenate([x[d], x[d + 1]])
        ye = np.concatenate([y[d], y[d + 1]])
        total += math.exp(-np.sum((xe - ye) ** 2) / h_e[d])
    want = total / (2 * horizon - 1)
    bw = jnp.asarray(np.concatenate([h_v, h_e]), jnp.float32)
    got = kernels.time_factorised(
        jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32), bw
    )
    np.testing.assert_allclose(float(got), want, rtol=1e-5)
    # Without the edges (the vertex terms alone) it is a different kernel.
    vertex_only = kernels.per_step(jnp.asarray(x), jnp.asarray(y), jnp.asarray(h_v))
    assert abs(float(vertex_only) - want) > 1e-3


def test_time_factorised_with_one_step_is_the_rbf_kernel():
    points = jax.random.normal(jax.random.key(6), (5, 1, 3))
    bw = kernels.bandwidth(points, "time_factorised")
    np.testing.assert_allclose(bw, [kernels.bandwidth(points, "rbf")], rtol=1e-6)
    K_tf, rep_tf = kernels.gram(points, bw, "time_factorised")
    K_rbf, rep_rbf = kernels.gram(points, bw[0], "rbf")
    # The default kernel is the RBF.
    np.testing.assert_array_equal(kernels.gram(points, bw[0])[0], K_rbf)
    np.testing.assert_allclose(K_tf, K_rbf, rtol=1e-6)
    np.testing.assert_allclose(rep_tf, rep_rbf, rtol=1e-5, atol=1e-7)


def test_single_particle_bandwidth_is_one():
    assert float(kernels.bandwidth(jnp.zeros((1, 3, 2)))) == 1.0


@pytest.mark.parametrize("kernel", kernels.KERNELS)
def test_gram_and_repulsive_match_autodiff(kernel):
    particles = jax.random.normal(jax.random.key(2), (5, 4, 2))
    bw = kernels.bandwidth(particles, kernel)
    k_fn = kernels.KERNEL_FUNCTIONS[kernel]
    K, repulsive = kernels.gram(particles, bw, kernel)
    K_ref = jax.vmap(lambda a: jax.vmap(lambda b: k_fn(a, b, bw))(particles))(particles)
    np.testing.assert_allclose(K, K_ref, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(np.diag(K), 1.0, rtol=1e-6)
    np.testing.assert_allclose(K, K.T, rtol=1e-6)
    # repulsive[i] = sum_j d/dx_j k(x_j, x_i), by autodiff of the scalar kernel.
    grad_first = jax.grad(k_fn, argnums=0)
    ref = jax.vmap(
        lambda xi: jax.vmap(lambda xj: grad_first(xj, xi, bw))(particles).sum(0)
    )(particles)
    np.testing.assert_allclose(repulsive, ref, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kernel", kernels.KERNELS)
def test_repulsive_term_vanishes_for_coincident_particles(kernel):
    particles = jnp.broadcast_to(jnp.arange(6.0).reshape(3, 2), (4, 3, 2))
    _, repulsive = kernels.gram(particles, kernels.bandwidth(particles, kernel), kernel)
    np.testing.assert_array_equal(repulsive, 0.0)
    assert np.all(np.isfinite(repulsive))


def test_one_particle_is_a_plain_gradient_step():
    particle = jax.random.normal(jax.random.key(3), (1, 4, 2))
    score = jax.random.normal(jax.random.key(4), (1, 4, 2))
    np.testing.assert_allclose(
        kernels.svgd_direction(particle, score), score, rtol=1e-6
    )


def test_repulsion_pushes_two_particles_apart():
    particles = jnp.array([[[0.0, 0.0]], [[0.5, 0.0]]])
    phi = kernels.svgd_direction(particles, jnp.zeros_like(particles))
    assert phi[0, 0, 0] < 0 < phi[1, 0, 0]


def _gmm_log_prob(x):
    means = jnp.array([[-2.0, 0.0], [2.0, 0.0]])
    sq = jnp.sum((x[None] - means) ** 2, axis=-1)
    return jax.nn.logsumexp(-0.5 * sq / 0.5**2)


def _run_svgd(log_prob, particles, step, iters, kernel="rbf"):
    score_fn = jax.vmap(jax.grad(lambda p: log_prob(p.reshape(-1))))

    def body(p, _):
        return p + step * kernels.svgd_direction(p, score_fn(p), kernel=kernel), None

    return jax.lax.scan(body, particles, None, length=iters)[0]


def test_svgd_covers_both_modes_of_a_gaussian_mixture():
    # Modes at (+-2, 0), std 0.5, equal mass; particles start from N(0, 1).
    init = jax.random.normal(jax.random.key(5), (40, 1, 2))
    final = np.asarray(_run_svgd(_gmm_log_prob, init, 0.05, 1500)).reshape(40, 2)
    near_left = np.linalg.norm(final - np.array([[-2.0, 0.0]]), axis=1) < 1.25
    near_right = np.linalg.norm(final - np.array([[2.0, 0.0]]), axis=1) < 1.25
    # Both modes hold at least a quarter of the particles, almost none are lost between.
    assert near_left.sum() >= 10 and near_right.sum() >= 10, (
        near_left.sum(),
        near_right.sum(),
    )
    assert near_left.sum() + near_right.sum() >= 38
    # The repulsive term keeps each mode spread (gradient ascent would collapse it to
    # a point): the within-mode std is near 0.5, certainly above 0.3.
    for mask in (near_left, near_right):
        assert final[mask].std(axis=0).mean() > 0.3


def test_svgd_matches_a_gaussian_target():
    mean, std = np.array([1.0, -0.5]), 0.7

    def log_prob(x):
        return -0.5 * jnp.sum((x - mean) ** 2) / std**2

    init = jax.random.normal(jax.random.key(6), (100, 1, 2))
    final = np.asarray(_run_svgd(log_prob, init, 0.1, 1000)).reshape(100, 2)
    # 100 particles: mean within 0.1 (~ 1.4 std errors), std within 15 %.
    np.testing.assert_allclose(final.mean(0), mean, atol=0.1)
    np.testing.assert_allclose(final.std(0), std, rtol=0.15)


def test_unknown_kernel_is_rejected():
    with pytest.raises(ValueError, match="'laplace'"):
        kernels.bandwidth(jnp.zeros((2, 1, 1)), "laplace")


@pytest.mark.parametrize("kernel", kernels.KERNELS)
@pytest.mark.parametrize("normalisation", ["mean", "kernel_sum"])
def test_svgd_direction_matches_numpy(kernel, normalisation):
    # Eq. (15) written pair by pair: phi_i = sum_j [k_ji s_j + d k_ji / d x_j] / Z_i
    # with Z_i = m ("mean") or sum_j k_ji ("kernel_sum"); the structured kernels
    # clique by clique (eq. 21).
    m, horizon, nu = 4, 3, 2
    x = np.asarray(jax.random.normal(jax.random.key(1), (m, horizon, nu)), np.float64)
    s = np.asarray(jax.random.normal(jax.random.key(2), (m, horizon, nu)), np.float64)
    if kernel == "rbf":
        cliques = [tuple(range(horizon))]
        h = np.array([_np_median_bandwidth(x)])
    else:
        cliques = _np_cliques(horizon, kernel)
        h = _np_clique_bandwidths(x, kernel)
    phi = np.zeros_like(x)
    for i in range(m):
        total, z = np.zeros((horizon, nu)), 0.0
        for j in range(m):
            k, grad = 0.0, np.zeros((horizon, nu))
            for c, steps in enumerate(cliques):
                d = x[j, list(steps)] - x[i, list(steps)]
                kc = math.exp(-np.sum(d**2) / h[c]) / len(cliques)
                k += kc
                grad[list(steps)] += -2.0 * d / h[c] * kc
            total += k * s[j] + grad
            z += k
        phi[i] = total / (m if normalisation == "mean" else z)
    got = kernels.svgd_direction(
        jnp.asarray(x, jnp.float32),
        jnp.asarray(s, jnp.float32),
        kernel=kernel,
        normalisation=normalisation,
    )
    np.testing.assert_allclose(np.asarray(got), phi, atol=1e-5)


def test_unknown_normalisation_is_rejected():
    particles = jnp.zeros((2, 3, 1))
    with pytest.raises(ValueError, match="normalisation"):
        kernels.svgd_direction(particles, particles, normalisation="sum")
