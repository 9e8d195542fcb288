"""Screw algebra: group axioms, duality, power balance, inertial wrench vs Newton–Euler.

Seeded random samples (float64); tolerances are stated per test.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrobot import screw
from helpers import assert_close, central_difference

N = 16  # random samples per property
TOL = 1e-12


def _rng(seed):
    return np.random.default_rng(seed)


def _rot(rng):
    """Random rotation (QR of a Gaussian matrix, det +1) — independent of so3_exp."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _pose(rng):
    return _rot(rng), rng.normal(size=3)


def _hat_np(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def test_hat_vee_cross():
    rng = _rng(0)
    for _ in range(N):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(screw.hat(a) @ b, np.cross(a, b), atol=TOL)
        np.testing.assert_allclose(screw.cross(a, b), np.cross(a, b), atol=TOL)
        np.testing.assert_allclose(screw.vee(screw.hat(a)), a, atol=TOL)
    # broadcasting over a stack (the robot uses (3 legs, 3) arrays)
    A, B = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    np.testing.assert_allclose(screw.cross(A, B), np.cross(A, B), atol=TOL)


def test_matvec_matches_matmul():
    rng = _rng(1)
    A, v = rng.normal(size=(4, 3, 3)), rng.normal(size=(4, 3))
    np.testing.assert_allclose(screw.matvec(A, v), np.einsum("nij,nj->ni", A, v), atol=TOL)


def test_adjoint_of_product_is_product_of_adjoints():
    rng = _rng(2)
    for _ in range(N):
        Ta, Tb = _pose(rng), _pose(rng)
        Rab, pab = screw.compose(Ta, Tb)
        np.testing.assert_allclose(
            screw.adjoint(Rab, pab), screw.adjoint(*Ta) @ screw.adjoint(*Tb), atol=1e-12
        )
        Ri, pi = screw.inverse(Ta)
        np.testing.assert_allclose(screw.adjoint(Ri, pi) @ screw.adjoint(*Ta), np.eye(6), atol=1e-12)


def test_transform_matches_adjoint_matrix_and_is_rigid_motion():
    rng = _rng(3)
    for _ in range(N):
        R, p = _pose(rng)
        xi, w = rng.normal(size=6), rng.normal(size=6)
        Ad = np.asarray(screw.adjoint(R, p))
        np.testing.assert_allclose(screw.transform_twist(R, p, xi), Ad @ xi, atol=TOL)
        np.testing.assert_allclose(screw.transform_wrench(R, p, w), Ad @ w, atol=TOL)
        # Physical meaning: the velocity of the body point at the new origin p,
        # written by hand from v_q = v_o + ω × (q − o) with q = p in frame 0.
        om0 = R @ xi[:3]
        v_origin1 = R @ xi[3:]  # velocity of the point at the old origin (= p in frame 0)
        v0 = v_origin1 + np.cross(om0, np.zeros(3) - p)
        np.testing.assert_allclose(screw.transform_twist(R, p, xi)[3:], v0, atol=TOL)


def test_ad_is_derivative_of_adjoint():
    """d/dt Ad(T0 · (exp(tω̂), t v))|_{t=0} = Ad(T0) ad(ξ)  (jvp, exact)."""
    rng = _rng(4)

    @jax.jit
    def dAd(R0, p0, xi):
        def Ad_t(t):
            return screw.adjoint(*screw.compose((R0, p0), (screw.so3_exp(t * xi[:3]), t * xi[3:])))
        return jax.jvp(Ad_t, (0.0,), (1.0,))[1]

    for _ in range(N):
        R0, p0 = _pose(rng)
        xi = rng.normal(size=6)
        np.testing.assert_allclose(dAd(R0, p0, xi), screw.adjoint(R0, p0) @ screw.ad(xi), atol=1e-11)


def test_bracket_jacobi_and_antisymmetry():
    rng = _rng(5)
    for _ in range(N):
        a, b, c = rng.normal(size=(3, 6))
        br = screw.bracket
        np.testing.assert_allclose(screw.ad(a) @ b, br(a, b), atol=TOL)
        np.testing.assert_allclose(br(a, b), -br(b, a), atol=TOL)
        jac = br(a, br(b, c)) + br(b, br(c, a)) + br(c, br(a, b))
        np.testing.assert_allclose(jac, np.zeros(6), atol=1e-11)
        # ad of a bracket is the commutator of the ads (Lie-algebra homomorphism)
        np.testing.assert_allclose(
            screw.ad(br(a, b)), screw.ad(a) @ screw.ad(b) - screw.ad(b) @ screw.ad(a), atol=1e-11
        )


def test_reciprocal_product_invariant_under_change_of_frame_and_point():
    rng = _rng(6)
    for _ in range(N):
        R, p = _pose(rng)
        xi, w, eta = rng.normal(size=(3, 6))
        # written out by hand: ω·m + v·f
        assert abs(screw.reciprocal(xi, w) - (xi[:3] @ w[3:] + xi[3:] @ w[:3])) < TOL
        np.testing.assert_allclose(
            screw.reciprocal(screw.transform_twist(R, p, xi), screw.transform_wrench(R, p, w)),
            screw.reciprocal(xi, w), atol=1e-12)
        a, b = rng.normal(size=(2, 3))
        np.testing.assert_allclose(
            screw.reciprocal(screw.move_twist(xi, a, b), screw.move_wrench(w, a, b)),
            screw.reciprocal(xi, w), atol=1e-12)
        # infinitesimal version: [ξ, η] ∘ w + η ∘ ad*(ξ) w = 0
        np.testing.assert_allclose(
            screw.reciprocal(screw.bracket(xi, eta), w) + screw.reciprocal(eta, screw.ad_wrench(xi, w)),
            0.0, atol=1e-12)


def test_move_matches_point_velocity_and_moment_by_hand():
    rng = _rng(7)
    om, v_a, f, m_a, a, b = rng.normal(size=(6, 3))
    xi_b = screw.move_twist(np.concatenate([om, v_a]), a, b)
    np.testing.assert_allclose(xi_b[3:], v_a + np.cross(om, b - a), atol=TOL)
    # a force f through a point q: moment about a is (q − a) × f, about b (q − b) × f
    q = rng.normal(size=3)
    w_a = np.concatenate([f, np.cross(q - a, f)])
    np.testing.assert_allclose(screw.move_wrench(w_a, a, b)[3:], np.cross(q - b, f), atol=TOL)


def test_so3_exp_rotation_and_gradient_at_zero():
    rng = _rng(8)
    for _ in range(4):
        w = rng.normal(size=3)
        R = np.asarray(screw.so3_exp(w))
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(R) - 1) < 1e-12
        np.testing.assert_allclose(R @ w, w, atol=1e-12)  # axis is fixed
    J = jax.jit(jax.jacfwd(screw.so3_exp))(jnp.zeros(3))
    assert np.all(np.isfinite(J))
    for k in range(3):
        np.testing.assert_allclose(J[:, :, k], _hat_np(np.eye(3)[k]), atol=1e-12)
    g = jax.jit(jax.grad(lambda w: jnp.sum(screw.so3_exp(w) ** 3)))(jnp.zeros(3))
    assert np.all(np.isfinite(g))


def _body_sample(rng):
    """Parameters of a rigid body moving along a smooth curve (positions only, no screws)."""
    Q = _rot(rng)
    Ib = Q @ np.diag(rng.uniform(0.5, 2.0, size=3)) @ Q.T  # non-diagonal body inertia
    return dict(R0=_rot(rng), w=rng.normal(size=(2, 3)), c=rng.normal(size=(3, 3)), Ib=Ib,
                mass=rng.uniform(0.5, 3.0), o=rng.normal(size=3), t=rng.uniform(-1, 1))


def _batch(samples):
    return {k: jnp.asarray(np.stack([s[k] for s in samples])) for k in samples[0]}


def _R_of(b, t):
    return screw.so3_exp(t * b["w"][0] + t * t * b["w"][1]) @ b["R0"]


def _c_of(b, t):
    return b["c"][0] + t * b["c"][1] + t * t * t * b["c"][2]


def _omega_of(b, t):
    R, Rd = jax.jvp(lambda s: _R_of(b, s), (t,), (jnp.ones_like(t),))
    return screw.vee(Rd @ R.T)  # Ṙ Rᵀ = ω̂


def _vel_of(b, t):
    return jax.jvp(lambda s: _c_of(b, s), (t,), (jnp.ones_like(t),))[1]


def _d_dt(f, t):
    return jax.jvp(f, (t,), (jnp.ones_like(t),))[1]


def _kinetic_by_hand(b, t):
    R, om, v = _R_of(b, t), _omega_of(b, t), _vel_of(b, t)
    return 0.5 * b["mass"] * v @ v + 0.5 * om @ (R @ b["Ib"] @ R.T) @ om


@jax.jit
@jax.vmap
def _power_balance(b):
    t = b["t"]
    R, om, v, c = _R_of(b, t), _omega_of(b, t), _vel_of(b, t), _c_of(b, t)
    omd, a = _d_dt(lambda s: _omega_of(b, s), t), _d_dt(lambda s: _vel_of(b, s), t)
    Ic = R @ b["Ib"] @ R.T
    dT = _d_dt(lambda s: _kinetic_by_hand(b, s), t)
    w = screw.inertial_wrench(b["mass"], Ic, om, omd, a)
    xi = jnp.concatenate([om, v])
    w_o = screw.inertial_wrench_at(b["mass"], Ic, om, omd, a, c, b["o"])
    return dict(
        dT=dT, P_c=screw.reciprocal(xi, w),
        P_o=screw.reciprocal(screw.move_twist(xi, c, b["o"]), w_o),
        T=_kinetic_by_hand(b, t), T_screw=screw.kinetic_energy(b["mass"], Ic, om, v),
        # Newton–Euler from momenta about the fixed point o
        dp=_d_dt(lambda s: b["mass"] * _vel_of(b, s), t),
        dH=_d_dt(lambda s: _R_of(b, s) @ b["Ib"] @ _R_of(b, s).T @ _omega_of(b, s)
                 + jnp.cross(_c_of(b, s) - b["o"], b["mass"] * _vel_of(b, s)), t),
        w_o=w_o,
    )


@pytest.fixture(scope="module")
def body_results():
    rng = _rng(9)
    return jax.tree_util.tree_map(np.asarray, _power_balance(_batch([_body_sample(rng) for _ in range(N)])))


def test_power_balance_inertial_wrench(body_results):
    """ξ ∘ w* = −dT/dt about the com and about any other point (1e-10 rel)."""
    r = body_results
    np.testing.assert_allclose(r["P_c"], -r["dT"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r["P_o"], -r["dT"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r["T_screw"], r["T"], rtol=1e-12)


def test_inertial_wrench_is_minus_momentum_rate_about_fixed_point(body_results):
    """Newton–Euler written from momenta: f* = −d(m v)/dt, m*_o = −dH_o/dt (1e-10 rel)."""
    r = body_results
    np.testing.assert_allclose(r["w_o"][:, :3], -r["dp"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r["w_o"][:, 3:], -r["dH"], rtol=1e-10, atol=1e-12)


def test_inertial_wrench_numbers_by_hand():
    """A hand case: I_c = diag(1, 2, 3), ω = (1, 2, 0), ω̇ = (0, 0, 1), a = (1, 0, 0), m = 2."""
    w = screw.inertial_wrench(2.0, np.diag([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 0.0]),
                              np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    # I ω = (1, 4, 0); ω × Iω = (2·0 − 0·4, 0·1 − 1·0, 1·4 − 2·1) = (0, 0, 2); I ω̇ = (0, 0, 3)
    np.testing.assert_allclose(w, [-2.0, 0.0, 0.0, 0.0, 0.0, -5.0], atol=TOL)
    # about o = (0, 1, 0) with c = 0: m*_o = m*_c + (c − o) × f* = (0,0,−5) + (0,−1,0)×(−2,0,0)
    w_o = screw.inertial_wrench_at(2.0, np.diag([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 0.0]),
                                   np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]),
                                   np.zeros(3), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(w_o[3:], [0.0, 0.0, -5.0 - 2.0], atol=TOL)


@pytest.mark.parametrize("mode", ["fwd", "rev"])
def test_autodiff_matches_central_differences(mode):
    rng = _rng(11)
    jac = jax.jacfwd if mode == "fwd" else jax.jacrev
    Ib = np.diag([0.3, 0.5, 0.7])

    def f(z):  # z = (rotation vector, ω, ω̇, a, c, o, p) -> a few screw outputs
        wv, om, omd, a, c, o, p = z.reshape(7, 3)
        R = screw.so3_exp(wv)
        wr = screw.inertial_wrench_at(1.7, R @ Ib @ R.T, om, omd, a, c, o)
        xi = screw.transform_twist(R, p, jnp.concatenate([om, a]))
        return jnp.concatenate([wr, xi, screw.transform_wrench(R, p, wr),
                                screw.bracket(xi, wr), screw.reciprocal(xi, wr)[None]])

    f = jax.jit(f)
    J = jax.jit(jac(f))
    for _ in range(3):
        z = rng.normal(size=21)
        assert_close(J(z), central_difference(f, z, eps=1e-6), rtol=1e-6, atol=1e-7)
