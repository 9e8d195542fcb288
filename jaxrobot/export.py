"""MJCF export of a described parallel robot; ``python -m jaxrobot.export stewart > stewart.xml``.

Tree: every chain of the description (the platform's coordinate chain, then the
legs) is a branch of bodies from the world body. All frames are parallel to the
base frame at home, so a body's ``pos`` is the difference of home points and a
joint's ``axis`` its home axis. Consecutive joints whose intermediate link carries
no mass share one body (MuJoCo composes the joints of a body in order, which is
the product of exponentials), so no massless body appears; bodies on one link are
merged into one ``inertial`` (total mass, combined com, parallel-axis inertia).
Joint ``ref`` = the home value, so ``qpos`` equals the description's joint value.

Loops: each ``S`` cut is an equality ``connect`` between the site at the leg's end
and the site at the platform point (C cuts are not exported). Actuators: a motor
(gear 1) on every actuated joint (``ctrl[:n_act]``: the actuator forces or torques
``u``) and one on every platform-chain joint (``ctrl[n_act:]``: the generalized
disturbance ``d`` in the order of ``y``). Viscous friction of the actuated joints
is their ``damping``; Coulomb friction is not exported.

MuJoCo needs a positive inertia along every rotating axis: zero principal values
(a rod's axial inertia) become ``axial_eps``. Equality constraints are soft in
MuJoCo; the solver settings make them stiff (Newton, tolerance 1e-12,
``solref = (2·timestep, 1)``, ``solimp = (0.9999, 0.9999, 0.001)``).

This CLI module is the one place in ``jaxrobot`` that writes a file (``--out``).
"""
from __future__ import annotations

import argparse
import sys
from typing import Optional

import numpy as np

from jaxrobot.robots import parallel as pr


def _f(v) -> str:
    return " ".join(f"{float(a):.17g}" for a in np.atleast_1d(np.asarray(v, float)))


def _merge(masses, coms, inertias):
    """One rigid body of several: mass, com, inertia about the com (3, 3)."""
    m = float(np.sum(masses))
    if m <= 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = np.sum(np.asarray(masses)[:, None] * np.asarray(coms), 0) / m
    I = np.zeros((3, 3))
    for mi, ci, Ii in zip(masses, coms, inertias):
        r = np.asarray(ci) - c
        I += np.asarray(Ii) + mi * (r @ r * np.eye(3) - np.outer(r, r))
    return m, c, I


def _chain_xml(prefix, kinds, cp, body_links, joint_names, damping, indent, inner, axial_eps, sites):
    """Nested bodies of one chain; ``inner`` is appended inside the last body; ``sites`` (name, point)
    go into the last body."""
    axis, point, home = (np.asarray(v, float) for v in (cp.axis, cp.point, cp.home))
    mass, com, inertia = (np.asarray(v, float) for v in (cp.mass, cp.com, cp.inertia))
    k_n = len(kinds)
    on_link = [[b for b, l in enumerate(body_links) if l == k] for k in range(k_n)]
    groups, cur = [], [0]
    for k in range(1, k_n):
        if on_link[k - 1]:
            groups.append(cur)
            cur = [k]
        else:
            cur.append(k)
    groups.append(cur)
    lines, closes, origin_prev = [], [], np.zeros(3)
    for gi, g in enumerate(groups):
        o = point[g[0]]
        pad = "  " * (indent + gi)
        lines.append(f'{pad}<body name="{prefix}_b{gi}" pos="{_f(o - origin_prev)}">')
        for k in g:
            jtype = "hinge" if kinds[k] == "R" else "slide"
            lines.append(f'{pad}  <joint name="{joint_names[k]}" type="{jtype}" pos="{_f(point[k] - o)}" '
                         f'axis="{_f(axis[k])}" ref="{_f(home[k])}" damping="{_f(damping.get(k, 0.0))}"/>')
        bodies = on_link[g[-1]]
        m, c, I = _merge(mass[bodies], com[bodies], inertia[bodies]) if bodies else (0.0, np.zeros(3), np.zeros((3, 3)))
        if m <= 0:
            m, c = 1e-9, o
        w, V = np.linalg.eigh(I)
        I = V @ np.diag(np.maximum(w, axial_eps)) @ V.T
        lines.append(f'{pad}  <inertial pos="{_f(c - o)}" mass="{_f(m)}" '
                     f'fullinertia="{_f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>')
        if bodies:
            lines.append(f'{pad}  <geom type="sphere" size="0.01" pos="{_f(c - o)}"/>')
        if gi == len(groups) - 1:
            for name, p in sites:
                lines.append(f'{pad}  <site name="{name}" pos="{_f(np.asarray(p) - o)}" size="0.01"/>')
            lines.extend(inner)
        closes.append(f"{pad}</body>")
        origin_prev = o
    return lines + closes[::-1]


def mjcf_string(desc: pr.Description, params: Optional[pr.Params] = None, timestep: float = 1e-4,
                integrator: str = "RK4", solref: Optional[tuple] = None,
                solimp: tuple = (0.9999, 0.9999, 0.001), axial_eps: float = 1e-10) -> str:
    """The MJCF text of a described robot (numbers from ``params``, default the description's)."""
    params = pr.default_params(desc, xp=np) if params is None else params
    st = pr._structure(desc)
    if solref is None:
        solref = (2.0 * timestep, 1.0)
    end, anchor, origin = (np.asarray(v, float) for v in (params.end, params.anchor, params.origin))
    plat_names = [f"y_{desc.coordinate_names[c]}" for c in st.plat_coords]
    plat_sites = [(f"anchor{i}", origin + anchor[i]) for i in range(len(desc.legs))]
    body_xml = _chain_xml("platform", st.plat_kinds, params.platform, st.plat_body_links, plat_names, {}, 2, [],
                          axial_eps, plat_sites)
    viscous = np.asarray(params.viscous, float)
    motors, eqs = [], []
    for i, leg in enumerate(desc.legs):
        if st.leg_cut[i] != "S":
            raise ValueError(f"leg {leg.name!r}: only S cuts can be exported to MJCF")
        names = [f"{leg.name}_q{k}" for k in range(len(leg.joints))]
        damping = {k: viscous[a] for a, (li, k) in enumerate(st.actuated) if li == i}
        body_xml += _chain_xml(leg.name, st.leg_kinds[i], params.legs[i], st.leg_body_links[i], names, damping, 2,
                               [], axial_eps, [(f"{leg.name}_end", end[i])])
        eqs.append(f'    <connect name="loop_{leg.name}" site1="{leg.name}_end" site2="anchor{i}" '
                   f'solref="{_f(solref)}" solimp="{_f(solimp)}"/>')
    for a, (i, k) in enumerate(st.actuated):
        motors.append(f'    <motor name="u{a}" joint="{desc.legs[i].name}_q{k}" gear="1"/>')
    for j in range(st.n):
        k = st.plat_coords.index(j)
        motors.append(f'    <motor name="d_{desc.coordinate_names[j]}" joint="{plat_names[k]}" gear="1"/>')
    return f"""<mujoco model="{desc.name}">
  <!-- generated by jaxrobot.export from the description {desc.name!r} -->
  <compiler angle="radian" autolimits="true" balanceinertia="false"/>
  <option timestep="{_f(timestep)}" integrator="{integrator}" gravity="0 0 {_f(-float(params.g))}"
          solver="Newton" tolerance="1e-12" iterations="100" ls_iterations="50" jacobian="dense">
    <flag contact="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0" density="0" rgba="0.4 0.5 0.8 1"/>
  </default>
  <worldbody>
{chr(10).join(body_xml)}
  </worldbody>
  <equality>
{chr(10).join(eqs)}
  </equality>
  <actuator>
{chr(10).join(motors)}
  </actuator>
</mujoco>
"""


def qpos_index(desc: pr.Description) -> np.ndarray:
    """MuJoCo qpos (= qvel) index of each toolkit full coordinate ``(q_legs…, y)``."""
    st = pr._structure(desc)
    n_plat = len(st.plat_kinds)
    legs, off = [], n_plat
    for size in st.leg_sizes:
        legs += list(range(off, off + size))
        off += size
    y = [st.plat_coords.index(j) for j in range(st.n)]
    return np.array(legs + y)


def main(argv=None) -> int:
    from jaxrobot import robots

    ap = argparse.ArgumentParser(prog="python -m jaxrobot.export", description=__doc__.splitlines()[0])
    ap.add_argument("robot", help="a robot built from a description, e.g. stewart or delta")
    ap.add_argument("--out", default=None, help="write to this file instead of stdout")
    ap.add_argument("--timestep", type=float, default=1e-4, help="MuJoCo time step [s] (> 0)")
    args = ap.parse_args(argv)
    if not args.timestep > 0:
        ap.error(f"--timestep must be > 0, got {args.timestep}")
    if args.robot not in robots.names():
        ap.error(f"unknown robot {args.robot!r}; known: {list(robots.names())}")
    import importlib

    module = importlib.import_module(robots._MODULES[args.robot]) if args.robot in robots._MODULES else None
    desc = getattr(module, "DESCRIPTION", None)
    if desc is None:
        ap.error(f"robot {args.robot!r} is not built from a description (no DESCRIPTION in its module)")
    try:
        text = mjcf_string(desc, timestep=args.timestep)
    except ValueError as e:
        ap.error(str(e))
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
