"""Parallel robots from a description: kinematics, dynamics, control model, plant, spec.

Description (static NamedTuples of Python numbers, base frame, z up, SI units)
--------------------------------------------------------------------------
Every chain — each leg, and the platform's *coordinate chain* — is a serial
chain of elementary joints in product-of-exponentials form (Lynch & Park),
written at the robot's **home configuration** (all frames parallel to the base
frame there):

- ``Joint(kind, axis, point, home, actuated, limits)``: ``"R"`` (revolute about
  the unit ``axis`` through ``point``) or ``"P"`` (prismatic along ``axis``);
  ``home`` is the joint's value at the home configuration (e.g. the leg length)
  and the joint's displacement is ``q − home``. Composite joints are expanded by
  :func:`U` (two R with intersecting axes), :func:`C` (R and P on one axis) and
  :func:`spherical` (three R); a spherical or cylindrical joint *at the
  platform* is the loop cut instead (below).
- ``Body(link, mass, com, inertia)``: rigidly attached to the chain after its
  joint ``link`` (index into the chain's elementary joints), with centre of mass
  ``com`` and rotational inertia ``inertia`` (3, 3) about it, both at home in
  the base frame. Several bodies may share a link (e.g. an elbow pin).
- ``Leg(name, joints, bodies, cut, anchor)``: the chain from the base towards the
  platform; ``cut`` is the joint that closes the loop on the platform point
  ``anchor`` (platform frame): ``"S"`` (the leg's end point, the point
  ``Leg.end`` at home, coincides with the anchor: 3 constraints) or
  ``("C", axis)`` (the end point lies on the line through the anchor along
  ``axis``, platform frame: 2 constraints; the joint's rotation about ``axis``
  is free; needs a non-rotating platform and leg axes parallel to ``axis``).
  ``ik`` names a closed-form inverse kinematics of the leg (``"ups"``,
  ``"rus"``, ``"rr_planar"``, see :func:`leg_inverse_kinematics`) or is None.
- ``Platform(joints, coordinates, bodies, origin)``: the coordinate chain from the
  base to the platform: its joint values are the controlled coordinates
  ``y`` (``coordinates[k]`` is the index in ``y`` of chain joint ``k``); the
  platform frame is the chain's last link, with origin ``origin`` at home. E.g.
  the Stewart platform's ``P_x P_y P_z R_z R_y R_x`` gives
  ``y = (p, φ, θ, ψ)``, ``R = Rz(ψ) Ry(θ) Rx(φ)``; the 3UPS/PU's central PU chain
  ``P_z R_x R_y`` gives ``y = (z, α, β)`` and carries the slider as a body.
- ``Description(name, legs, platform, g, workspace, ...)``.

Kinematics. Chain forward kinematics ``T_k(q) = Π_{j≤k} exp(ξ_j (q_j − home_j))``,
body pose ``(R_k, R_k c⁰ + p_k)``, inertia ``R_k I⁰ R_kᵀ``. The platform pose
``(R_p(y), p_p(y))``; leg i's anchor ``B_i = p_p + R_p b_i``.
Actuated joint values (leg lengths, arm angles) ``l(y)``; actuation Jacobian
``J = ∂l/∂y`` (n_act, n).

Dynamics, two routes (MODELS.md §0, §2):

1. ``route="screw"`` (every leg has a closed-form IK): the seed's way. Platform
   twist about its origin ``ξ_p = (ω, v_O) = T(y) ẏ``; each leg body's twist about
   its centre of mass ``ξ_k = J_k(y) ξ_p`` with the 6×6 *body screw Jacobian*
   ``J_k`` of leg IK ∘ leg FK with respect to the platform pose; the platform
   chain's own bodies (platform, slider) from the chain directly; accelerations
   ``ξ̇_k = J_k T ÿ + d/dt(J_k T) ẏ``; inertial wrenches
   (:func:`jaxrobot.screw.inertial_wrench`) and gravity; virtual work
   ``Σ_k δξ_k ∘ (w*_k + w_g,k) + δlᵀ u + δyᵀ d = 0`` gives::

       M(y) ÿ + h(y, ẏ) = J(y)ᵀ (u − f(l̇)) + d,
       M = Σ_k (J_k T)ᵀ M_k (J_k T),   h = −Σ_k (J_k T)ᵀ (w*_k|_{ÿ=0} + w_g,k)

   ``f(l̇) = c l̇ + f_c tanh(l̇ / v_s)`` is the actuator-joint friction of the params.
2. ``route="uk"`` (general): branch chains + Udwadia–Kalaba. Full coordinates
   ``q = (q_leg1, …, q_legL, y)``; the unconstrained tree (legs and the platform
   chain, each a serial chain from the base) has ``M(q) q̈ = Q(q, q̇, u)`` from the
   same body-twist / inertial-wrench sums with ``q`` in place of ``y``; the cuts give
   ``φ(q) = 0`` and ``A q̈ = b`` (:func:`jaxrobot.constraints.holonomic_constraint_matrices`),
   Baumgarte-stabilised (``alpha``, ``beta`` of the params), and after each control
   period a Newton projection of the leg coordinates (``y`` held). The reduced
   model follows from ``q̇ = T_q ẏ`` (``A_legs T_legs = −A_y``): ``M_r = T_qᵀ M T_q``,
   ``h_r = T_qᵀ (M Ṫ_q ẏ − Q_passive)``, ``B_r = T_q[act]ᵀ``.

Where both apply they agree to round-off (``tests/test_parallel.py``).

Shapes: one sample per call; ``y`` (n,), ``u`` (n_act,) with n_act = n for a
control model (``B`` square); the screw-route state is ``(y, ẏ)`` (2n,), the
U-K state ``(q, q̇)`` (2 n_q,).

Choices: potential energy zero at base z = 0; rotational inertias about axes
that carry no energy (a rod's axial spin) may be 0 (kept out of every solve:
the mass matrices are SPD as long as every coordinate moves some mass); the
closed-form IK branches are the ones of the home configuration (fixed at build
time); the numeric FK is Newton from home with an implicit-function gradient;
every solve is :mod:`jaxrobot.linalg`'s unrolled LDLᵀ/LU (no LAPACK call in a
closed loop), the U-K route's leg solves block by block (leg i's cut rows depend on
its own joints only, so ``∂φ/∂q_legs`` is block diagonal).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxrobot import linalg
from jaxrobot import screw
from jaxrobot.constraints import baumgarte_rhs, holonomic_constraint_matrices, udwadia_kalaba
from jaxrobot.plant import ControlModel, Plant

Array = Any


# --------------------------------------------------------------------------
# Description.


class Joint(NamedTuple):
    """An elementary joint at the home configuration (base frame)."""

    kind: str  # "R" | "P"
    axis: tuple  # (3,) unit axis
    point: tuple = (0.0, 0.0, 0.0)  # (3,) a point on the axis (R); the joint origin (P)
    home: float = 0.0  # joint value at home
    actuated: bool = False
    limits: Optional[tuple] = None  # (lo, hi) of the joint value (stroke), checked by check_pose
    name: str = ""


class Body(NamedTuple):
    """A rigid body on link ``link`` of its chain (home configuration, base frame)."""

    link: int
    mass: float
    com: tuple  # (3,)
    inertia: Any  # (3, 3) about the com, or (3,) principal values along the base axes
    name: str = ""


class Leg(NamedTuple):
    name: str
    joints: tuple  # of Joint (elementary)
    bodies: tuple  # of Body
    end: tuple  # (3,) the cut point at home (base frame)
    anchor: tuple  # (3,) the platform point it is cut on (platform frame)
    cut: Any = "S"  # "S" | ("C", axis (3,) in the platform frame)
    ik: Optional[str] = None  # closed-form IK: "ups" | "rus" | "rr_planar" | None


class Platform(NamedTuple):
    joints: tuple  # of Joint: the coordinate chain from the base
    coordinates: tuple  # y index of each chain joint
    bodies: tuple  # of Body on the chain (platform, payload, slider, ...)
    origin: tuple  # (3,) platform-frame origin at home (base frame)


class Description(NamedTuple):
    name: str
    legs: tuple
    platform: Platform
    coordinate_names: tuple
    coordinate_units: tuple
    g: float = 9.81
    workspace: Optional[tuple] = None  # ((lo, hi), ...) per coordinate, None = unbounded
    workspace_radius: Optional[float] = None  # |(y0, y1)| ≤ radius (a cylinder), or None
    singular_tol: float = 1e-3  # σ_min/σ_max of J (and of the constraint Jacobian) below this: singular
    friction_viscous: float = 0.0  # c [N s/m or N m s] on every actuated joint
    friction_coulomb: float = 0.0  # f_c [N or N m]
    friction_velocity: float = 0.01  # v_s of the tanh [m/s or rad/s]
    baumgarte: float = 50.0  # ω_n of the U-K route's Baumgarte term [1/s]


# helpers that build joints


def _unit(v) -> tuple:
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    if not n > 0:
        raise ValueError(f"joint axis must be nonzero, got {v}")
    return tuple(float(a) for a in v / n)


def R(axis, point=(0.0, 0.0, 0.0), home=0.0, actuated=False, limits=None, name="") -> Joint:
    """Revolute joint about ``axis`` through ``point``."""
    return Joint("R", _unit(axis), tuple(map(float, point)), float(home), actuated, limits, name)


def P(axis, point=(0.0, 0.0, 0.0), home=0.0, actuated=False, limits=None, name="") -> Joint:
    """Prismatic joint along ``axis`` (``point`` only locates its frame for the peers)."""
    return Joint("P", _unit(axis), tuple(map(float, point)), float(home), actuated, limits, name)


def U(axis1, axis2, point, name="") -> tuple:
    """Universal joint: R about ``axis1`` then R about ``axis2`` (moving with the first), same point."""
    return (R(axis1, point, name=f"{name}_1"), R(axis2, point, name=f"{name}_2"))


def C(axis, point, home_slide=0.0, name="") -> tuple:
    """Cylindrical joint: R about and P along ``axis``."""
    return (R(axis, point, name=f"{name}_r"), P(axis, point, home_slide, name=f"{name}_p"))


def spherical(point, name="") -> tuple:
    """Spherical joint inside a chain: R about x, y, z through ``point``."""
    return tuple(R(e, point, name=f"{name}_{c}") for e, c in zip(np.eye(3), "xyz"))


def rod_inertia(transverse: float, direction) -> np.ndarray:
    """Inertia (3, 3) of a slender rod along ``direction``: ``I_t (I − s sᵀ)``, axial 0."""
    s = np.asarray(_unit(direction))
    return transverse * (np.eye(3) - np.outer(s, s))


def _perp_frame(s0) -> tuple[np.ndarray, np.ndarray]:
    """Two unit axes (a1, a2) with (a1, a2, s0) right-handed orthonormal; a1 horizontal if possible."""
    s0 = np.asarray(s0, float)
    a1 = np.cross(s0, [0.0, 0.0, 1.0])
    if np.linalg.norm(a1) < 1e-9:
        a1 = np.cross(s0, [1.0, 0.0, 0.0])
    a1 = a1 / np.linalg.norm(a1)
    a2 = np.cross(s0, a1)
    return a1, a2


def ups_leg(name, base, end, anchor, m1, e1, I1, m2, e2, I2, stroke=None, axis1=None) -> Leg:
    """A UPS leg: U at ``base``, actuated P (value = leg length), S at ``end`` (on platform point ``anchor``).

    Lower part (on the U): mass m1, com ``base + e1 s``, transverse inertia I1;
    upper part (piston): m2, com ``end − e2 s``, I2; axial inertias 0.
    ``axis1``: the U's first axis (default horizontal, ⊥ the home leg).
    """
    base, end = np.asarray(base, float), np.asarray(end, float)
    L = end - base
    l0 = float(np.linalg.norm(L))
    s0 = L / l0
    if axis1 is None:
        a1, a2 = _perp_frame(s0)
    else:
        a1 = np.asarray(_unit(axis1))
        if abs(a1 @ s0) > 1e-9:
            raise ValueError(f"leg {name}: the U's first axis must be perpendicular to the home leg")
        a2 = np.cross(s0, a1)
    joints = (*U(a1, a2, base, name=f"{name}_u"), P(s0, end, l0, actuated=True, limits=stroke, name=f"{name}_p"))
    bodies = (Body(1, m1, tuple(base + e1 * s0), rod_inertia(I1, s0), f"{name}_lower"),
              Body(2, m2, tuple(end - e2 * s0), rod_inertia(I2, s0), f"{name}_upper"))
    return Leg(name, joints, bodies, tuple(end), tuple(map(float, anchor)), "S", "ups")


# --------------------------------------------------------------------------
# Static structure and traced parameters.


class ChainParams(NamedTuple):
    """Traced numbers of one chain (k elementary joints, nb bodies)."""

    axis: Array  # (k, 3)
    point: Array  # (k, 3)
    home: Array  # (k,)
    mass: Array  # (nb,)
    com: Array  # (nb, 3) at home
    inertia: Array  # (nb, 3, 3) at home


class Params(NamedTuple):
    """Traced parameters of a built robot (scale, perturb, vmap, differentiate any leaf)."""

    legs: tuple  # ChainParams per leg
    platform: ChainParams
    end: Array  # (L, 3) cut points of the legs at home (base frame)
    anchor: Array  # (L, 3) platform points (platform frame)
    origin: Array  # (3,) platform origin at home
    g: Array
    viscous: Array  # (n_act,) actuator-joint viscous friction
    coulomb: Array  # (n_act,) Coulomb friction (tanh-smoothed)
    v_s: Array  # () tanh velocity
    alpha: Array  # Baumgarte damping (U-K route)
    beta: Array  # Baumgarte stiffness (U-K route)
    projection: Array  # 1.0: project onto φ = 0 after each control period (U-K route)


def _inertia(I) -> np.ndarray:
    I = np.asarray(I, float)
    return np.diag(I) if I.shape == (3,) else I


def _chain_params(joints, bodies, xp=jnp) -> ChainParams:
    f = lambda v: xp.asarray(np.asarray(v, float))
    return ChainParams(
        axis=f([j.axis for j in joints]), point=f([j.point for j in joints]), home=f([j.home for j in joints]),
        mass=f([b.mass for b in bodies]).reshape(len(bodies)),
        com=f([b.com for b in bodies]).reshape(len(bodies), 3),
        inertia=f([_inertia(b.inertia) for b in bodies]).reshape(len(bodies), 3, 3))


def default_params(desc: Description, xp=jnp) -> Params:
    """The description's numbers as a traced parameter pytree (current default float dtype;
    ``xp=numpy`` gives float64 NumPy arrays, e.g. for exporters)."""
    f = lambda v: xp.asarray(v, dtype=float)
    n_act = sum(j.actuated for leg in desc.legs for j in leg.joints)
    w = desc.baumgarte
    return Params(
        legs=tuple(_chain_params(leg.joints, leg.bodies, xp) for leg in desc.legs),
        platform=_chain_params(desc.platform.joints, desc.platform.bodies, xp),
        end=f([leg.end for leg in desc.legs]), anchor=f([leg.anchor for leg in desc.legs]),
        origin=f(desc.platform.origin), g=f(desc.g),
        viscous=xp.full((n_act,), desc.friction_viscous, dtype=float),
        coulomb=xp.full((n_act,), desc.friction_coulomb, dtype=float),
        v_s=f(desc.friction_velocity), alpha=f(w), beta=f(w), projection=f(1.0))


def scale_inertia(params: Params, factor: Array) -> Params:
    """Every mass and rotational inertia × ``factor`` (geometry unchanged)."""
    sc = lambda c: c._replace(mass=c.mass * factor, inertia=c.inertia * factor)
    return params._replace(legs=tuple(sc(c) for c in params.legs), platform=sc(params.platform))


def with_friction(params: Params, viscous=0.0, coulomb=0.0, v_s=None) -> Params:
    """Actuator-joint friction ``c l̇ + f_c tanh(l̇/v_s)`` on every actuated joint."""
    like = params.viscous
    return params._replace(viscous=jnp.broadcast_to(jnp.asarray(viscous, like.dtype), like.shape),
                           coulomb=jnp.broadcast_to(jnp.asarray(coulomb, like.dtype), like.shape),
                           v_s=params.v_s if v_s is None else jnp.asarray(v_s, like.dtype))


# --------------------------------------------------------------------------
# Chain kinematics.


def _rodrigues(axis: Array, angle: Array) -> Array:
    """Rotation (3, 3) by ``angle`` about the unit ``axis``."""
    K = screw.hat(axis)
    return jnp.eye(3, dtype=K.dtype) + jnp.sin(angle) * K + (1.0 - jnp.cos(angle)) * (K @ K)


def _joint_motion(kind: str, axis: Array, point: Array, d: Array) -> tuple[Array, Array]:
    """``exp(ξ d)`` as (R, p): rotation about the line (axis, point) or translation along axis."""
    if kind == "R":
        Rj = _rodrigues(axis, d)
        return Rj, point - Rj @ point
    return jnp.eye(3, dtype=axis.dtype), axis * d


def chain_links(kinds: Sequence[str], cp: ChainParams, q: Array) -> list:
    """Poses ``T_k = Π_{j≤k} exp(ξ_j (q_j − home_j))`` (R (3,3), p (3,)) of every link."""
    Rc = jnp.eye(3, dtype=jnp.result_type(q, cp.axis))
    pc = jnp.zeros(3, Rc.dtype)
    out = []
    for k, kind in enumerate(kinds):
        Rj, pj = _joint_motion(kind, cp.axis[k], cp.point[k], q[k] - cp.home[k])
        Rc, pc = Rc @ Rj, Rc @ pj + pc
        out.append((Rc, pc))
    return out


def _apply(T, x):
    return T[0] @ x + T[1]


def _body_poses(links, cp: ChainParams, body_links) -> tuple[list, list]:
    """Orientations (relative to home) and centres of mass of a chain's bodies."""
    Rs, cs = [], []
    for i, k in enumerate(body_links):
        Rs.append(links[k][0])
        cs.append(_apply(links[k], cp.com[i]))
    return Rs, cs


# --------------------------------------------------------------------------
# Closed-form leg inverse kinematics (one sample; q absolute joint values).


def _two_angle(a1, a2, s0, s):
    """Angles (q1, q2) with ``Rot(a1, q1) Rot(a2, q2) s0 = s`` for orthonormal right-handed (a1, a2, s0)."""
    x, y, z = s @ a1, s @ a2, s @ s0
    # Rot(a1,q1) Rot(a2,q2) s0 = (sin q2, −sin q1 cos q2, cos q1 cos q2) in (a1, a2, s0)
    return jnp.arctan2(-y, z), jnp.arctan2(x, jnp.sqrt(y * y + z * z))


def _ik_ups(cp: ChainParams, B: Array, branch) -> Array:
    """UPS leg: U at A = point[0] (axes a1, a2), P along s0 = axis[2] with value = |B − A|."""
    A = cp.point[0]
    L = B - A
    l = jnp.sqrt(L @ L)
    q1, q2 = _two_angle(cp.axis[0], cp.axis[1], cp.axis[2], L / l)
    return jnp.stack([q1 + cp.home[0], q2 + cp.home[1], l])


def _ik_rus(cp: ChainParams, B: Array, end0: Array, branch) -> Array:
    """R (axis w through O) – U at the elbow E (axes a1, a2) – rod of fixed length to the S at B.

    ``|B − E(q)| = ℓ`` with ``E(q) = O + Rot(w, q)(E0 − O)``, ``r = E0 − O ⊥ w``:
    ``K cos q + L sin q = (|d|² + |r|² − ℓ²)/2``, ``d = B − O``; ``branch`` (±1, fixed at
    build time) picks the home solution. The U angles from the rod direction in
    the arm frame.
    """
    w, O, E0 = cp.axis[0], cp.point[0], cp.point[1]
    r = E0 - O
    r = r - w * (w @ r)
    ell_v = end0 - E0
    ell2 = ell_v @ ell_v
    d = B - O - w * (w @ (E0 - O))  # relative to the arm's plane (its offset along w is constant)
    K, Lc = d @ r, d @ jnp.cross(w, r)
    rho = jnp.sqrt(K * K + Lc * Lc)
    c = (d @ d + r @ r - ell2) / 2.0
    q = jnp.arctan2(Lc, K) + branch * jnp.arccos(jnp.clip(c / rho, -1.0, 1.0))
    Ra = _rodrigues(w, q)
    E = O + Ra @ (E0 - O)
    s = Ra.T @ (B - E)
    s = s / jnp.sqrt(s @ s)
    q1, q2 = _two_angle(cp.axis[1], cp.axis[2], ell_v / jnp.sqrt(ell2), s)
    return jnp.stack([q + cp.home[0], q1 + cp.home[1], q2 + cp.home[2]])


def _ik_rr_planar(cp: ChainParams, B: Array, end0: Array, branch) -> Array:
    """Two R joints with parallel axes u (through O1, O2) reaching the line through B along u."""
    u, O1, O2 = cp.axis[0], cp.point[0], cp.point[1]
    perp = lambda v: v - u * (u @ v)
    r1, r2 = perp(O2 - O1), perp(end0 - O2)
    L1, L2 = jnp.sqrt(r1 @ r1), jnp.sqrt(r2 @ r2)
    e1 = r1 / L1
    e2 = jnp.cross(u, e1)
    g0 = jnp.arctan2(r2 @ e2, r2 @ e1)  # home angle of link 2 relative to link 1
    t = perp(B - O1)
    t1, t2 = t @ e1, t @ e2
    cg = jnp.clip((t1 * t1 + t2 * t2 - L1 * L1 - L2 * L2) / (2 * L1 * L2), -1.0, 1.0)
    sg = branch * jnp.sqrt(jnp.maximum(1.0 - cg * cg, jnp.finfo(cg.dtype).tiny))
    gam = jnp.arctan2(sg, cg)
    a = jnp.arctan2(t2, t1) - jnp.arctan2(L2 * sg, L1 + L2 * cg)
    return jnp.stack([a + cp.home[0], gam - g0 + cp.home[1]])


# --------------------------------------------------------------------------
# The built robot.


class _Structure(NamedTuple):
    """Static (hashable) structure of a description."""

    leg_kinds: tuple  # per leg: tuple of "R"/"P"
    leg_body_links: tuple
    leg_ik: tuple  # per leg: IK name or None
    leg_branch: tuple  # per leg: ±1 branch of the closed-form IK
    leg_cut: tuple  # per leg: "S" or ("C", axis)
    plat_kinds: tuple
    plat_coords: tuple
    plat_body_links: tuple
    actuated: tuple  # ((leg, joint), ...) in actuator order
    n: int  # controlled coordinates
    leg_sizes: tuple


def _structure(desc: Description) -> _Structure:
    actuated = tuple((i, k) for i, leg in enumerate(desc.legs) for k, j in enumerate(leg.joints) if j.actuated)
    return _Structure(
        leg_kinds=tuple(tuple(j.kind for j in leg.joints) for leg in desc.legs),
        leg_body_links=tuple(tuple(b.link for b in leg.bodies) for leg in desc.legs),
        leg_ik=tuple(leg.ik for leg in desc.legs),
        leg_branch=tuple(1.0 for _ in desc.legs),
        leg_cut=tuple(leg.cut if isinstance(leg.cut, str) else (leg.cut[0], tuple(map(float, leg.cut[1])))
                      for leg in desc.legs),
        plat_kinds=tuple(j.kind for j in desc.platform.joints),
        plat_coords=tuple(int(c) for c in desc.platform.coordinates),
        plat_body_links=tuple(b.link for b in desc.platform.bodies),
        actuated=actuated,
        n=len(desc.coordinate_names),
        leg_sizes=tuple(len(leg.joints) for leg in desc.legs),
    )


class Robot:
    """A parallel robot built from a :class:`Description` (functions of ``(params, ...)``, one sample).

    Attributes of interest: ``n`` (controlled coordinates), ``n_act``, ``n_q``
    (U-K coordinates), ``route``; methods below. Build with :func:`build`.
    """

    def __init__(self, desc: Description, route: str = "auto"):
        check_description(desc)
        self.desc = desc
        st = _structure(desc)
        self.n, self.n_act = st.n, len(st.actuated)
        self.n_q = sum(st.leg_sizes) + st.n
        closed = all(ik is not None for ik in st.leg_ik)
        if route == "auto":
            route = "screw" if closed else "uk"
        if route not in ("screw", "uk"):
            raise ValueError(f"route must be 'auto', 'screw' or 'uk', got {route!r}")
        if route == "screw" and not closed:
            raise ValueError(f"robot {desc.name!r}: the screw route needs a closed-form IK on every leg; "
                             f"legs without one: {[l.name for l in desc.legs if l.ik is None]}")
        self.route = route
        self._st = st
        self._ups_rods = False
        self.home_y = self._home_coordinates()
        # branches of the closed-form IKs: the ones that reproduce the home configuration
        p0 = default_params(desc)
        branches = []
        for i, leg in enumerate(desc.legs):
            if leg.ik in ("rus", "rr_planar"):
                errs = []
                for br in (1.0, -1.0):
                    self._st = st._replace(leg_branch=tuple(br if j == i else 1.0 for j in range(len(desc.legs))))
                    q = np.asarray(self._leg_ik(p0, i, *self.platform_pose(p0, jnp.asarray(self.home_y))))
                    errs.append(np.max(np.abs(q - np.asarray(p0.legs[i].home))))
                branches.append(1.0 if errs[0] <= errs[1] else -1.0)
            else:
                branches.append(1.0)
        self._st = st._replace(leg_branch=tuple(branches))
        self._ups_rods = route == "screw" and self._check_ups_rods()
        self.default_params = lambda: default_params(desc)

    # ---- kinematics -------------------------------------------------------

    def _home_coordinates(self) -> np.ndarray:
        y = np.zeros(self._st.n)
        for k, j in enumerate(self.desc.platform.joints):
            y[self._st.plat_coords[k]] = j.home
        return y

    def _chain_q(self, y: Array) -> Array:
        """The platform chain's joint values from y."""
        return y[jnp.asarray(self._st.plat_coords)]

    def platform_links(self, params: Params, y: Array) -> list:
        return chain_links(self._st.plat_kinds, params.platform, self._chain_q(y))

    def platform_pose(self, params: Params, y: Array) -> tuple[Array, Array]:
        """``(R_p, p_p)``: platform orientation (relative to home) and origin position."""
        Rl, pl = self.platform_links(params, y)[-1]
        return Rl, Rl @ params.origin + pl

    def anchors(self, params: Params, y: Array) -> Array:
        """Platform points ``B_i = p_p + R_p b_i`` (L, 3)."""
        Rp, pp = self.platform_pose(params, y)
        return pp + params.anchor @ Rp.T

    def _leg_ik(self, params: Params, i: int, Rp: Array, pp: Array) -> Array:
        cp, kind = params.legs[i], self._st.leg_ik[i]
        B = pp + Rp @ params.anchor[i]
        br = self._st.leg_branch[i]
        if kind == "ups":
            return _ik_ups(cp, B, br)
        if kind == "rus":
            return _ik_rus(cp, B, params.end[i], br)
        if kind == "rr_planar":
            return _ik_rr_planar(cp, B, params.end[i], br)
        raise ValueError(f"leg {self.desc.legs[i].name!r} has no closed-form IK")

    def leg_coordinates(self, params: Params, y: Array) -> tuple:
        """Every leg's joint values (closed-form IK of the platform pose), a tuple of (k_i,)."""
        Rp, pp = self.platform_pose(params, y)
        return tuple(self._leg_ik(params, i, Rp, pp) for i in range(len(self.desc.legs)))

    def full_coordinates(self, params: Params, y: Array) -> Array:
        """U-K coordinates ``q = (q_leg1, …, y)`` of y: closed-form IK where every leg has one,
        otherwise Newton on φ = 0 from the home configuration (y held)."""
        if all(k is not None for k in self._st.leg_ik):
            return jnp.concatenate([*self.leg_coordinates(params, y), y])
        q = jnp.concatenate([*[c.home for c in params.legs], y])
        for _ in range(10):
            q = self._newton_legs(params, q)
        return q

    def actuated_values(self, params: Params, y: Array) -> Array:
        """Actuated joint values ``l(y)`` (n_act,): leg lengths, arm angles."""
        if self.route == "screw" or all(k is not None for k in self._st.leg_ik):
            legs = self.leg_coordinates(params, y)
            return jnp.stack([legs[i][k] for i, k in self._st.actuated])
        return self._actuated_of_q(self.full_coordinates(params, y))

    def _actuated_of_q(self, q: Array) -> Array:
        off = np.cumsum((0,) + self._st.leg_sizes)
        return q[jnp.asarray([off[i] + k for i, k in self._st.actuated])]

    def actuation_jacobian(self, params: Params, y: Array) -> Array:
        """``J = ∂l/∂y`` (n_act, n); ``l̇ = J ẏ`` (UPS legs: rows ``s_iᵀ [−r̂_i, I] T``)."""
        if self._ups_rods:
            T, _, _ = self.platform_twist_map(params, y, jnp.zeros_like(y))
            r, _, s, _ = self._ups_legs(params, y)
            return jnp.einsum("li,lin->ln", s, T[None, 3:, :] - screw.hat(r) @ T[None, :3, :])
        return jax.jacfwd(lambda v: self.actuated_values(params, v))(y)

    def forward_kinematics(self, params: Params, l: Array, iters: int = 8, y0: Array | None = None) -> Array:
        """y of the actuated values ``l`` (n_act = n): Newton from home (``iters`` static steps),
        gradient by the implicit-function theorem (one final Newton step carries it)."""
        lt = jax.lax.stop_gradient(l)
        prm = jax.lax.stop_gradient(params)
        y = jnp.asarray(self.home_y if y0 is None else y0, dtype=jnp.result_type(l, float))
        f = lambda v, p, t: self.actuated_values(p, v) - t

        def newton(_, y):
            return y - linalg.solve(jax.jacfwd(f)(y, prm, lt), f(y, prm, lt))

        y = jax.lax.stop_gradient(jax.lax.fori_loop(0, iters, newton, y))
        J = jax.lax.stop_gradient(jax.jacfwd(f)(y, prm, lt))
        return y - linalg.solve(J, f(y, params, l))

    # ---- bodies -----------------------------------------------------------

    def _masses(self, params: Params):
        m = [params.platform.mass] + [c.mass for c in params.legs]
        I = [params.platform.inertia] + [c.inertia for c in params.legs]
        return jnp.concatenate(m), jnp.concatenate(I)

    def _leg_bodies_of_q(self, params: Params, i: int, q_leg: Array):
        links = chain_links(self._st.leg_kinds[i], params.legs[i], q_leg)
        return _body_poses(links, params.legs[i], self._st.leg_body_links[i])

    def _platform_bodies(self, params: Params, y: Array):
        return _body_poses(self.platform_links(params, y), params.platform, self._st.plat_body_links)

    def body_poses_full(self, params: Params, q: Array):
        """Orientations (nb, 3, 3) and coms (nb, 3) of every body from the U-K coordinates q."""
        Rs, cs = self._platform_bodies(params, q[-self.n:])
        off = 0
        for i, k in enumerate(self._st.leg_sizes):
            r, c = self._leg_bodies_of_q(params, i, q[off:off + k])
            Rs, cs, off = Rs + r, cs + c, off + k
        return jnp.stack(Rs), jnp.stack(cs)

    def _leg_bodies_of_pose(self, params: Params, Rp: Array, pp: Array):
        Rs, cs = [], []
        for i in range(len(self.desc.legs)):
            r, c = self._leg_bodies_of_q(params, i, self._leg_ik(params, i, Rp, pp))
            Rs, cs = Rs + r, cs + c
        return jnp.stack(Rs), jnp.stack(cs)

    def screw_jacobians(self, params: Params, y: Array) -> Array:
        """Body screw Jacobians ``J_k`` (nb_legs, 6, 6): platform twist about its origin
        ``(ω, v_O)`` → leg body k's twist about its com ``(ω_k, v_ck)``."""
        Rp, pp = self.platform_pose(params, y)

        def twist(xi):
            (_, _), (Rd, cd) = jax.jvp(lambda R_, p_: self._leg_bodies_of_pose(params, R_, p_),
                                       (Rp, pp), (screw.hat(xi[:3]) @ Rp, xi[3:]))
            Rs, _ = self._leg_bodies_of_pose(params, Rp, pp)
            return jnp.concatenate([screw.vee(Rd @ jnp.swapaxes(Rs, -1, -2)), cd], -1)

        return jax.vmap(twist, out_axes=-1)(jnp.eye(6, dtype=Rp.dtype))

    def _twists_screw(self, params: Params, y: Array, yd: Array):
        """(R (nb,3,3), c (nb,3), ω (nb,3), v_c (nb,3)) of every body, screw route.

        Platform-chain bodies from the chain; leg bodies as ``J_k ξ_p`` (the jvp of leg
        IK ∘ FK along the platform twist ``ξ_p = (ω, v_O)``).
        """
        (Rq, cq), (Rdq, cdq) = jax.jvp(lambda v: tuple(map(jnp.stack, self._platform_bodies(params, v))), (y,), (yd,))
        (Rp, pp), (Rpd, ppd) = jax.jvp(lambda v: self.platform_pose(params, v), (y,), (yd,))
        omega_p = screw.vee(Rpd @ Rp.T)  # ξ_p = (ω, v_O) = T(y) ẏ
        (Rl, cl), (Rdl, cdl) = jax.jvp(lambda R_, p_: self._leg_bodies_of_pose(params, R_, p_),
                                       (Rp, pp), (screw.hat(omega_p) @ Rp, ppd))
        Rs, cs = jnp.concatenate([Rq, Rl]), jnp.concatenate([cq, cl])
        Rd, cd = jnp.concatenate([Rdq, Rdl]), jnp.concatenate([cdq, cdl])
        return Rs, cs, screw.vee(Rd @ jnp.swapaxes(Rs, -1, -2)), cd

    def _twists_full(self, params: Params, q: Array, qd: Array):
        (Rs, cs), (Rd, cd) = jax.jvp(lambda v: self.body_poses_full(params, v), (q,), (qd,))
        return Rs, cs, screw.vee(Rd @ jnp.swapaxes(Rs, -1, -2)), cd

    def _rigid_terms(self, params: Params, twists: Callable, q: Array, qd: Array, platform_only: bool = False):
        """``M`` (k, k) and ``h`` (k,) of ``M q̈ + h = Q`` by virtual work over every body.

        ``twists(q, q̇) -> (R, c, ω, v_c)``; ``J_k = ∂(ω_k, v_k)/∂q̇``; ``h`` is minus the
        generalized inertial + gravity force at ``q̈ = 0``: inertial wrench
        ``(−m a_c, −(I ω̇ + ω × I ω))`` with ``(ω̇, a_c) = ∂(ω, v)/∂q q̇``, gravity ``−m g e_z``.
        """
        m, I0 = (params.platform.mass, params.platform.inertia) if platform_only else self._masses(params)
        Jw, Jv = jax.jacfwd(lambda v: twists(q, v)[2:])(qd)  # (nb, 3, k) each
        (Rs, _, om, _), (_, _, omd, ac) = jax.jvp(lambda x: twists(x, qd), (q,), (qd,))
        Ic = Rs @ I0 @ jnp.swapaxes(Rs, -1, -2)
        M = jnp.einsum("b,bik,bil->kl", m, Jv, Jv) + jnp.einsum("bik,bij,bjl->kl", Jw, Ic, Jw)
        grav = jnp.zeros(3, m.dtype).at[2].set(params.g)
        f = m[:, None] * (ac + grav)  # −(inertial + gravity) force
        mom = jnp.einsum("bij,bj->bi", Ic, omd) + jnp.cross(om, jnp.einsum("bij,bj->bi", Ic, om))
        h = jnp.einsum("bik,bi->k", Jv, f) + jnp.einsum("bik,bi->k", Jw, mom)
        return M, h

    def potential_energy(self, params: Params, cs: Array) -> Array:
        m, _ = self._masses(params)
        return params.g * jnp.sum(m * cs[:, 2])

    # ---- screw route ------------------------------------------------------

    def mass_bias(self, params: Params, y: Array, yd: Array) -> tuple[Array, Array]:
        """``(M(y), h(y, ẏ))`` of ``M ÿ + h = Jᵀ u + d`` (no friction), screw route.

        UPS legs with rod bodies take the closed-form sums of :meth:`_ups_mass_bias`;
        everything else :meth:`mass_bias_generic` (the same virtual work by autodiff).
        """
        if self._ups_rods:
            return self._ups_mass_bias(params, y, yd)
        return self.mass_bias_generic(params, y, yd)

    def mass_bias_generic(self, params: Params, y: Array, yd: Array) -> tuple[Array, Array]:
        """Screw route with every body's screw Jacobian by autodiff (the reference)."""
        return self._rigid_terms(params, lambda a, b: self._twists_screw(params, a, b), y, yd)

    def platform_twist_map(self, params: Params, y: Array, yd: Array):
        """``T(y)`` (6, n), ``ξ_p = T ẏ`` (6,) and ``Ṫ ẏ`` (6,): the platform twist ``(ω, v_O)``
        about its origin and its rate at ``ÿ = 0``."""
        def tw(a, b):
            (Rp, _), (Rd, pd) = jax.jvp(lambda v: self.platform_pose(params, v), (a,), (b,))
            return jnp.concatenate([screw.vee(Rd @ Rp.T), pd])

        T = jax.jacfwd(lambda v: tw(y, v))(yd)
        xi, xid = jax.jvp(lambda v: tw(v, yd), (y,), (yd,))
        return T, xi, xid

    def _ups_legs(self, params: Params, y: Array):
        """Per-leg quantities of UPS legs (arrays over legs): A, r = R_p b, B, l, s and the
        leg numbers m1, e1, I1, m2, e2, I2 read off the rod bodies."""
        Rp, pp = self.platform_pose(params, y)
        r = params.anchor @ Rp.T
        A = jnp.stack([c.point[0] for c in params.legs])
        L = pp + r - A
        l = jnp.sqrt(jnp.sum(L * L, -1))
        s0 = jnp.stack([c.axis[2] for c in params.legs])
        m1 = jnp.stack([c.mass[0] for c in params.legs])
        m2 = jnp.stack([c.mass[1] for c in params.legs])
        e1 = jnp.sum((jnp.stack([c.com[0] for c in params.legs]) - A) * s0, -1)
        e2 = jnp.sum((params.end - jnp.stack([c.com[1] for c in params.legs])) * s0, -1)
        I1 = 0.5 * jnp.stack([jnp.trace(c.inertia[0]) for c in params.legs])
        I2 = 0.5 * jnp.stack([jnp.trace(c.inertia[1]) for c in params.legs])
        return r, l, L / l[:, None], (m1, e1, I1, m2, e2, I2)

    def _ups_mass_bias(self, params: Params, y: Array, yd: Array):
        """Closed-form screw route for UPS legs whose two parts are rods on the leg axis.

        The virtual work of both leg parts (lower ``(−m1 e1 s̈, −I1 ω̇_i)`` about
        ``A + e1 s``, upper ``(−m2 (a_B − e2 s̈), −I2 ω̇_i)`` about ``B − e2 s``, ``ω_i = s × ṡ``)
        and their weights, through the transposed leg screw Jacobians, is one force at ``B_i``
        (``robots/ups_pu.py`` derives it)::

            F_Bi = −(m2 I + μ_i P_i) a_Bi + 2 l̇_i ν_i ṡ_i − m2 e2 |ṡ_i|² s_i
                   + (m2 e2 − m1 e1) g P_i e_z / l_i − m2 g e_z,
            μ = (I1 + I2 + m1 e1² + m2 e2² − 2 m2 e2 l)/l²,  ν = μ + m2 e2 / l

        projected with ``K_i = ∂v_Bi/∂ẏ = [−r̂_i, I] T``: ``M_legs = Σ K_iᵀ (m2 I + μ_i P_i) K_i``,
        ``h_legs = −Σ K_iᵀ F_Bi|_{ÿ=0}``. The platform chain's bodies by :meth:`_rigid_terms`.
        """
        M, h = self._rigid_terms(params, lambda a, b: self._twists_platform(params, a, b), y, yd, platform_only=True)
        T, xi, xid = self.platform_twist_map(params, y, yd)
        r, l, s, (m1, e1, I1, m2, e2, I2) = self._ups_legs(params, y)
        om, vO, omd, aO = xi[:3], xi[3:], xid[:3], xid[3:]
        K = T[None, 3:, :] - screw.hat(r) @ T[None, :3, :]  # (L, 3, n)
        vB = vO + jnp.cross(om, r)
        aB = aO + jnp.cross(omd, r) + jnp.cross(om, jnp.cross(om, r))
        ld = jnp.sum(s * vB, -1)
        sd = (vB - s * ld[:, None]) / l[:, None]
        Ie = I1 + I2 + m1 * e1**2 + m2 * e2**2
        mu = (Ie - 2 * m2 * e2 * l) / l**2
        nu = mu + m2 * e2 / l
        Pa = aB - s * jnp.sum(s * aB, -1)[:, None]
        ez = jnp.zeros(3, s.dtype).at[2].set(1.0)
        grav = (m2 * e2 - m1 * e1) * params.g / l
        F = (-(m2[:, None] * aB + mu[:, None] * Pa) + (2 * ld * nu)[:, None] * sd
             - (m2 * e2 * jnp.sum(sd * sd, -1))[:, None] * s
             + grav[:, None] * (ez - s * s[:, 2:3]) - (m2 * params.g)[:, None] * ez)
        Meff = (m2 + mu)[:, None, None] * jnp.eye(3, dtype=s.dtype) - mu[:, None, None] * (s[:, :, None] * s[:, None, :])
        M = M + jnp.einsum("lin,lij,ljm->nm", K, Meff, K)
        h = h - jnp.einsum("lin,li->n", K, F)
        return M, h

    def _twists_platform(self, params: Params, y: Array, yd: Array):
        (Rq, cq), (Rdq, cdq) = jax.jvp(lambda v: tuple(map(jnp.stack, self._platform_bodies(params, v))), (y,), (yd,))
        return Rq, cq, screw.vee(Rdq @ jnp.swapaxes(Rq, -1, -2)), cdq

    def _check_ups_rods(self) -> bool:
        """Every leg a UPS leg (ups_leg layout) whose parts are rods with coms on the leg axis."""
        for leg in self.desc.legs:
            if leg.ik != "ups" or tuple(j.kind for j in leg.joints) != ("R", "R", "P") \
                    or tuple(b.link for b in leg.bodies) != (1, 2):
                return False
            s0, A = np.asarray(leg.joints[2].axis), np.asarray(leg.joints[0].point)
            P0 = np.eye(3) - np.outer(s0, s0)
            for b in leg.bodies:
                I = _inertia(b.inertia)
                if np.linalg.norm(P0 @ (np.asarray(b.com) - A)) > 1e-12 \
                        or not np.allclose(I, 0.5 * np.trace(I) * P0, atol=1e-15):
                    return False
        return True

    def _friction(self, params: Params, ld: Array) -> Array:
        return params.viscous * ld + params.coulomb * jnp.tanh(ld / params.v_s)

    def control_model(self, params: Params, y: Array, yd: Array) -> ControlModel:
        """Nominal ``M(y) ÿ + h(y, ẏ) = B(y) u`` (modelled friction in h); B = Jᵀ (screw) or T_actᵀ (U-K)."""
        if self.route == "screw":
            M, h = self.mass_bias(params, y, yd)
            J = self.actuation_jacobian(params, y)
            return ControlModel(M=M, h=h + J.T @ self._friction(params, J @ yd), B=J.T)
        return self.reduced_model(params, y, yd)

    def forward_dynamics(self, params: Params, y: Array, yd: Array, u: Array, d: Array | None = None) -> Array:
        """``ÿ = M⁻¹ (B u + d − h)`` (n,), friction of the params included."""
        cm = self.control_model(params, y, yd)
        rhs = cm.B @ u - cm.h
        if d is not None:
            rhs = rhs + d
        return linalg.solve_spd(cm.M, rhs)

    def inverse_dynamics(self, params: Params, y: Array, yd: Array, ydd: Array, d: Array | None = None) -> Array:
        """Actuator forces ``u = B⁻¹ (M ÿ + h − d)`` (n_act = n)."""
        cm = self.control_model(params, y, yd)
        F = cm.M @ ydd + cm.h
        if d is not None:
            F = F - d
        return linalg.solve(cm.B, F)

    def energy(self, params: Params, y: Array, yd: Array) -> tuple[Array, Array]:
        """(kinetic, potential) at (y, ẏ): ``½ Σ m|v|² + ωᵀIω`` and ``g Σ m z_c``."""
        if self.route == "screw":
            Rs, cs, om, v = self._twists_screw(params, y, yd)
        else:
            q = self.full_coordinates(params, y)
            qd = self.rate_map(params, q) @ yd
            Rs, cs, om, v = self._twists_full(params, q, qd)
        return self._kinetic(params, Rs, om, v), self.potential_energy(params, cs)

    def _kinetic(self, params, Rs, om, v):
        m, I0 = self._masses(params)
        Ic = Rs @ I0 @ jnp.swapaxes(Rs, -1, -2)
        return 0.5 * jnp.sum(m * jnp.sum(v * v, -1)) + 0.5 * jnp.sum(om * jnp.einsum("bij,bj->bi", Ic, om))

    # ---- U-K route --------------------------------------------------------

    def _leg_slices(self):
        off = np.cumsum((0,) + self._st.leg_sizes)
        return [slice(int(off[i]), int(off[i + 1])) for i in range(len(self._st.leg_sizes))]

    def constraint_residual(self, params: Params, q: Array) -> Array:
        """Loop closures φ(q) (m,): per leg, leg end − platform anchor (S: 3 rows; C: 2 rows ⊥ axis)."""
        y = q[-self.n:]
        Rp, pp = self.platform_pose(params, y)
        rows = []
        for i, sl in enumerate(self._leg_slices()):
            links = chain_links(self._st.leg_kinds[i], params.legs[i], q[sl])
            e = _apply(links[-1], params.end[i]) - (pp + Rp @ params.anchor[i])
            cut = self._st.leg_cut[i]
            if cut == "S":
                rows.append(e)
            else:
                a1, a2 = _perp_frame(cut[1])
                rows.append(jnp.stack([(Rp @ a1) @ e, (Rp @ a2) @ e]))
        return jnp.concatenate(rows)

    def tree_model(self, params: Params, q: Array, qd: Array, u: Array, d: Array | None = None):
        """Unconstrained tree ``M(q) q̈ = Q``: (M (n_q, n_q), Q (n_q,)) with u − friction on the actuated
        joints and d on y."""
        M, h = self._rigid_terms(params, lambda a, b: self._twists_full(params, a, b), q, qd)
        act = jnp.asarray(self._act_idx())
        Q = (-h).at[act].add(u - self._friction(params, qd[act]))
        if d is not None:
            Q = Q.at[-self.n:].add(d)
        return M, Q

    def _act_idx(self):
        off = np.cumsum((0,) + self._st.leg_sizes)
        return [int(off[i] + k) for i, k in self._st.actuated]

    def uk_dynamics(self, params: Params, q: Array, qd: Array, u: Array, d: Array | None = None,
                    stabilize: bool = False):
        """Udwadia–Kalaba ``(q̈, Qc_ideal, Qc_nonideal)`` (each (n_q,)); Baumgarte if ``stabilize``."""
        M, Q = self.tree_model(params, q, qd, u, d)
        phi = lambda x: self.constraint_residual(params, x)
        A, b = holonomic_constraint_matrices(phi, q, qd)
        if stabilize:
            b = baumgarte_rhs(A, b, phi(q), A @ qd, params.alpha, params.beta)
        return udwadia_kalaba(M, Q, A, b, None, full_rank=self._full_rank())

    def _full_rank(self) -> bool:
        # as many cut rows as leg coordinates: A has full row rank away from singularities
        rows = sum(3 if c == "S" else 2 for c in self._st.leg_cut)
        return rows == sum(self._st.leg_sizes)

    def _split_A(self, A):
        return A[:, :-self.n], A[:, -self.n:]

    def _cut_rows(self):
        off = np.cumsum((0,) + tuple(3 if c == "S" else 2 for c in self._st.leg_cut))
        return [slice(int(off[i]), int(off[i + 1])) for i in range(len(self._st.leg_cut))]

    def _solve_legs(self, A_l, rhs):
        """``A_l⁻¹ rhs`` (rhs (m,) or (m, k)) leg by leg: leg i's cut rows depend only on its own
        joints, so ``A_l`` is block diagonal; each block by the unrolled LU of
        :mod:`jaxrobot.linalg` (no LAPACK), a non-square block by its normal equations (the
        pseudo-inverse of a full-rank block: least squares or least norm)."""
        out = []
        for rows, cols in zip(self._cut_rows(), self._leg_slices()):
            Ai, bi = A_l[rows, cols], rhs[rows]
            m, k = Ai.shape
            if m == k:
                out.append(linalg.solve(Ai, bi))
            elif m > k:
                out.append(linalg.solve_spd(Ai.T @ Ai, Ai.T @ bi))
            else:
                out.append(Ai.T @ linalg.solve_spd(Ai @ Ai.T, bi))
        return jnp.concatenate(out)

    def rate_map(self, params: Params, q: Array) -> Array:
        """``T_q`` (n_q, n): ``q̇ = T_q ẏ`` on the constraint manifold."""
        A = jax.jacfwd(lambda x: self.constraint_residual(params, x))(q)
        A_l, A_y = self._split_A(A)
        return jnp.concatenate([-self._solve_legs(A_l, A_y), jnp.eye(self.n, dtype=A.dtype)])

    def reduced_model(self, params: Params, y: Array, yd: Array) -> ControlModel:
        """``M_r ÿ + h_r = B_r u`` from the U-K tree: ``q̇ = T_q ẏ``, ``q̈ = T_q ÿ + c``."""
        q = self.full_coordinates(params, y)
        T = self.rate_map(params, q)
        qd = T @ yd
        A, b = holonomic_constraint_matrices(lambda x: self.constraint_residual(params, x), q, qd)
        A_l, _ = self._split_A(A)
        c = jnp.concatenate([self._solve_legs(A_l, b), jnp.zeros(self.n, A.dtype)])
        M, Q = self.tree_model(params, q, qd, jnp.zeros(self.n_act, q.dtype))
        Ta = T[jnp.asarray(self._act_idx())]
        return ControlModel(M=T.T @ M @ T, h=T.T @ (M @ c - Q), B=Ta.T)

    def _newton_legs(self, params: Params, q: Array) -> Array:
        """One Newton (Gauss–Newton) step of the leg coordinates on φ = 0, y held."""
        A = jax.jacfwd(lambda x: self.constraint_residual(params, x))(q)
        A_l, _ = self._split_A(A)
        dq = self._solve_legs(A_l, self.constraint_residual(params, q))
        return q.at[:-self.n].add(-dq)

    def project(self, params: Params, state: Array) -> Array:
        """U-K state: Newton projection of the leg coordinates onto φ = 0 and of their rates
        onto A q̇ = 0, y and ẏ held; ``params.projection`` (traced 0/1) switches it."""
        q, qd = state[:self.n_q], state[self.n_q:]
        qp = self._newton_legs(params, self._newton_legs(params, q))
        qdp = self.rate_map(params, qp) @ qd[-self.n:]
        return state + params.projection * (jnp.concatenate([qp, qdp]) - state)

    # ---- plant ------------------------------------------------------------

    def plant(self) -> Plant:
        """The plant protocol: screw route state (y, ẏ); U-K route state (q, q̇).

        Its functions are jitted entry points (built once per robot): a built robot's
        dynamics is a deep autodiff graph, and eager calls (checks, tests) would otherwise
        dispatch thousands of small operations; inside an outer ``jit``/``vmap`` they inline.
        """
        if "_plant" not in self.__dict__:
            j = jax.jit
            if self.route == "screw":
                self._plant = Plant(dynamics=j(self._dyn_screw), output=self._out_screw,
                                    control_model=j(self.control_model), init_state=self._init_screw,
                                    extras=j(self._extras_screw))
            else:
                self._plant = Plant(dynamics=j(self._dyn_uk), output=self._out_uk, control_model=j(self.control_model),
                                    init_state=j(self._init_uk), extras=j(self._extras_uk), project=j(self.project))
        return self._plant

    def _dyn_screw(self, params, state, u, d):
        y, yd = state[:self.n], state[self.n:]
        return jnp.concatenate([yd, self.forward_dynamics(params, y, yd, u, d)])

    def _out_screw(self, params, state):
        return state[:self.n], state[self.n:]

    def _init_screw(self, params, y, yd):
        return jnp.concatenate([jnp.asarray(y), jnp.asarray(yd)])

    def _extras_screw(self, params, state, u, d):
        y, yd = state[:self.n], state[self.n:]
        J = self.actuation_jacobian(params, y)
        return {"actuated": self.actuated_values(params, y), "actuated_rates": J @ yd}

    def _dyn_uk(self, params, state, u, d):
        q, qd = state[:self.n_q], state[self.n_q:]
        qdd, _, _ = self.uk_dynamics(params, q, qd, u, d, stabilize=True)
        return jnp.concatenate([qd, qdd])

    def _out_uk(self, params, state):
        return state[self.n_q - self.n:self.n_q], state[2 * self.n_q - self.n:]

    def _init_uk(self, params, y, yd):
        q = self.full_coordinates(params, jnp.asarray(y))
        return jnp.concatenate([q, self.rate_map(params, q) @ jnp.asarray(yd)])

    def _extras_uk(self, params, state, u, d):
        q, qd = state[:self.n_q], state[self.n_q:]
        return {"residual": self.constraint_residual(params, q), "actuated": self._actuated_of_q(q),
                "actuated_rates": self._actuated_of_q(qd)}

    # ---- checks (concrete values, outside jit) -----------------------------

    def check_pose(self, params: Params, y, yd=None) -> None:
        """``ValueError`` if y is outside the workspace, an actuated joint out of its stroke,
        a leg unreachable, or the actuation Jacobian (near-)singular."""
        desc = self.desc
        y = np.asarray(y, dtype=float)
        names = desc.coordinate_names
        if y.shape != (self.n,):
            raise ValueError(f"{desc.name}: y must have shape ({self.n},) = {names}, got {y.shape}")
        if not np.all(np.isfinite(y)):
            raise ValueError(f"{desc.name}: y is not finite: {y}")
        if yd is not None:
            yd = np.asarray(yd, dtype=float)
            if yd.shape != (self.n,) or not np.all(np.isfinite(yd)):
                raise ValueError(f"{desc.name}: rates must be a finite ({self.n},) vector, got {yd}")
        if desc.workspace is not None:
            for i, (lo, hi) in enumerate(desc.workspace):
                if not lo - 1e-12 <= y[i] <= hi + 1e-12:
                    by = lo - y[i] if y[i] < lo else y[i] - hi
                    raise ValueError(f"{desc.name}: {names[i]} = {y[i]:.4g} {desc.coordinate_units[i]} is outside "
                                     f"the workspace [{lo}, {hi}] by {by:.3g}")
        if desc.workspace_radius is not None:
            r = float(np.hypot(y[0], y[1]))
            if r > desc.workspace_radius:
                raise ValueError(f"{desc.name}: |({names[0]}, {names[1]})| = {r:.4g} is outside the workspace "
                                 f"radius {desc.workspace_radius}")
        q, phi, J = (np.asarray(v) for v in self._jit("_pose_values")(params, jnp.asarray(y)))
        if not np.all(np.isfinite(phi)) or np.max(np.abs(phi)) > 1e-8:
            raise ValueError(f"{desc.name}: a leg cannot reach the platform at y = {y} "
                             f"(loop-closure error {np.max(np.abs(phi)):.3g} m)")
        acts = [desc.legs[i].joints[k] for i, k in self._st.actuated]
        l = self._actuated_of_q(jnp.asarray(q))
        for a, (j, v) in enumerate(zip(acts, np.asarray(l))):
            if j.limits is not None and not j.limits[0] <= v <= j.limits[1]:
                lo, hi = j.limits
                by = lo - v if v < lo else v - hi
                raise ValueError(f"{desc.name}: actuator {a + 1} ({j.name}) value {v:.4g} is outside its stroke "
                                 f"[{lo}, {hi}] by {by:.3g}")
        sv = np.linalg.svd(J, compute_uv=False)
        if not np.all(np.isfinite(sv)) or sv[-1] <= desc.singular_tol * sv[0]:
            ratio = sv[-1] / sv[0] if sv[0] > 0 else 0.0
            raise ValueError(f"{desc.name}: actuation Jacobian ∂l/∂y is (near-)singular at y = {y}: "
                             f"σ_min/σ_max = {ratio:.3g} <= {desc.singular_tol:g}")

    def _pose_values(self, params: Params, y: Array):
        """(q, φ(q), ∂l/∂y) of a pose: what :meth:`check_pose` looks at (one compile)."""
        q = self.full_coordinates(params, y)
        return q, self.constraint_residual(params, q), self.actuation_jacobian(params, y)

    def _jit(self, name):
        cache = self.__dict__.setdefault("_jits", {})
        if name not in cache:
            cache[name] = jax.jit(getattr(self, name))
        return cache[name]


def check_description(desc: Description) -> None:
    """``ValueError`` naming the first inconsistency of a description."""
    if not desc.legs:
        raise ValueError(f"robot {desc.name!r} needs at least one leg")
    n = len(desc.coordinate_names)
    plat = desc.platform
    if sorted(plat.coordinates) != list(range(n)) or len(plat.joints) != n:
        raise ValueError(f"robot {desc.name!r}: the platform chain must have one joint per coordinate "
                         f"({n}) and coordinates a permutation of 0..{n - 1}, got {plat.coordinates}")
    if len(desc.coordinate_units) != n:
        raise ValueError(f"robot {desc.name!r}: {n} coordinate names but {len(desc.coordinate_units)} units")
    if not plat.bodies:
        raise ValueError(f"robot {desc.name!r}: the platform chain needs at least one body")
    n_act = 0
    for chain, joints, bodies in [("platform", plat.joints, plat.bodies)] + [(l.name, l.joints, l.bodies) for l in desc.legs]:
        for j in joints:
            if j.kind not in ("R", "P"):
                raise ValueError(f"{chain}: joint kind must be 'R' or 'P' (expand U, C, S with the helpers), got {j.kind!r}")
            if abs(np.linalg.norm(j.axis) - 1.0) > 1e-9:
                raise ValueError(f"{chain}: joint {j.name!r} axis is not a unit vector: {j.axis}")
        for b in bodies:
            if not 0 <= b.link < len(joints):
                raise ValueError(f"{chain}: body {b.name!r} on link {b.link}, but the chain has {len(joints)} joints")
            if not b.mass >= 0:
                raise ValueError(f"{chain}: body {b.name!r} has negative mass {b.mass}")
            I = _inertia(b.inertia)
            if I.shape != (3, 3) or not np.allclose(I, I.T) or np.min(np.linalg.eigvalsh(I)) < -1e-12:
                raise ValueError(f"{chain}: body {b.name!r} inertia must be symmetric positive semi-definite (3, 3)")
    if any(j.actuated for j in plat.joints):
        raise ValueError(f"robot {desc.name!r}: platform-chain joints are coordinates, not actuators")
    for leg in desc.legs:
        n_act += sum(j.actuated for j in leg.joints)
        if leg.ik not in (None, "ups", "rus", "rr_planar"):
            raise ValueError(f"leg {leg.name!r}: unknown closed-form IK {leg.ik!r}")
        cut = leg.cut
        if not (cut == "S" or (isinstance(cut, tuple) and cut[0] == "C" and len(cut) == 2)):
            raise ValueError(f"leg {leg.name!r}: cut must be 'S' or ('C', axis), got {cut!r}")
        if cut != "S":
            if any(j.kind == "R" for j in plat.joints):
                raise ValueError(f"leg {leg.name!r}: a C cut needs a non-rotating platform (translations only)")
            u = np.asarray(_unit(cut[1]))
            if any(j.kind == "R" and abs(abs(np.dot(j.axis, u)) - 1) > 1e-9 for j in leg.joints):
                raise ValueError(f"leg {leg.name!r}: a C cut needs every R axis of the leg parallel to the cut axis")
    if n_act != n:
        raise ValueError(f"robot {desc.name!r}: {n_act} actuated joints for {n} coordinates (need one per coordinate)")
    # the home configuration must close every loop
    po = np.asarray(plat.origin, float)
    for leg in desc.legs:
        gap = np.asarray(leg.end, float) - (po + np.asarray(leg.anchor, float))
        if np.linalg.norm(gap if leg.cut == "S" else gap - np.dot(gap, _unit(leg.cut[1])) * np.asarray(_unit(leg.cut[1]))) > 1e-9:
            raise ValueError(f"leg {leg.name!r}: its end {leg.end} is not on the platform point origin + anchor "
                             f"= {tuple(po + np.asarray(leg.anchor))} at home")


def build(desc: Description, route: str = "auto") -> Robot:
    """The :class:`Robot` of a description (``route``: "auto" | "screw" | "uk")."""
    return Robot(desc, route)


# --------------------------------------------------------------------------
# Platform coordinate chains.


def platform_xyz_rpy(origin, bodies) -> Platform:
    """6-DOF platform, ``y = (p_x, p_y, p_z, φ, θ, ψ)``, ``R = Rz(ψ) Ry(θ) Rx(φ)``, home ``p = origin``."""
    o = tuple(map(float, origin))
    ex, ey, ez = np.eye(3)
    joints = (P(ex, o, o[0]), P(ey, o, o[1]), P(ez, o, o[2]), R(ez, o), R(ey, o), R(ex, o))
    return Platform(joints, (0, 1, 2, 5, 4, 3), tuple(Body(5, *b[1:]) if isinstance(b, Body) else b for b in bodies), o)


def platform_xyz(origin, bodies) -> Platform:
    """Translational platform, ``y = p``, home ``p = origin``."""
    o = tuple(map(float, origin))
    ex, ey, ez = np.eye(3)
    return Platform((P(ex, o, o[0]), P(ey, o, o[1]), P(ez, o, o[2])), (0, 1, 2),
                    tuple(Body(2, *b[1:]) for b in bodies), o)


def rus_leg(name, axis, pivot, elbow, end, anchor, arm_bodies=(), rod_mass=0.0, rod_transverse=0.0,
            limits=None) -> Leg:
    """An R–U–S limb (a Delta arm): actuated R about ``axis`` through ``pivot``; U at ``elbow``
    (first axis ∥ ``axis``); a rod of fixed length to the S at ``end`` (on the platform point ``anchor``).

    ``arm_bodies``: Body tuples on the arm (link 0; e.g. the arm and an elbow pin);
    the rod: mass ``rod_mass`` at mid-length, transverse inertia ``rod_transverse``, axial 0.
    """
    w = np.asarray(_unit(axis))
    elbow, end = np.asarray(elbow, float), np.asarray(end, float)
    s0 = (end - elbow) / np.linalg.norm(end - elbow)
    if abs(w @ s0) > 1e-9:
        raise ValueError(f"leg {name}: the rod must be perpendicular to the arm axis at home")
    a2 = np.cross(s0, w)
    joints = (R(w, pivot, actuated=True, limits=limits, name=f"{name}_arm"), *U(w, a2, elbow, name=f"{name}_elbow"))
    bodies = tuple(Body(0, *b[1:]) for b in arm_bodies)
    bodies += (Body(2, rod_mass, tuple(0.5 * (elbow + end)), rod_inertia(rod_transverse, s0), f"{name}_rod"),)
    return Leg(name, joints, bodies, tuple(end), tuple(map(float, anchor)), "S", "rus")


def rr_leg(name, axis, pivot, elbow, end, anchor, home=(0.0, 0.0), link_masses=(0.0, 0.0),
           link_inertias=(0.0, 0.0), limits=None) -> Leg:
    """A planar R–R–C limb (3-RRC): actuated R through ``pivot`` and passive R through ``elbow``, both
    about ``axis``, and a C joint along ``axis`` at ``end`` on the platform point ``anchor``.
    Uniform links (com at mid-length) of masses ``link_masses`` and centroidal inertias
    ``link_inertias`` about ``axis``; ``home`` the two joint values at home."""
    u = np.asarray(_unit(axis))
    pivot, elbow, end = (np.asarray(v, float) for v in (pivot, elbow, end))
    joints = (R(u, pivot, home[0], actuated=True, limits=limits, name=f"{name}_1"), R(u, elbow, home[1], name=f"{name}_2"))
    bodies = (Body(0, link_masses[0], tuple(0.5 * (pivot + elbow)), rod_inertia(link_inertias[0], elbow - pivot), f"{name}_link1"),
              Body(1, link_masses[1], tuple(0.5 * (elbow + end)), rod_inertia(link_inertias[1], end - elbow), f"{name}_link2"))
    return Leg(name, joints, bodies, tuple(end), tuple(map(float, anchor)), ("C", tuple(u)), "rr_planar")


def spec_fields(robot: Robot) -> dict:
    """RobotSpec fields every built robot shares (plant, params, kinematics, dynamics;
    the functions jitted entry points, see :meth:`Robot.plant`)."""
    return dict(
        plant=robot.plant(),
        default_params=robot.default_params,
        scale_inertia=scale_inertia,
        coordinates=tuple(robot.desc.coordinate_names),
        coordinate_units=tuple(robot.desc.coordinate_units),
        inverse_kinematics=jax.jit(robot.actuated_values),
        forward_dynamics=jax.jit(robot.forward_dynamics),
    )
