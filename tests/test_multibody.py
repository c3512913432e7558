"""The arm's multibody (qmadrc.multibody) against Pinocchio, an independent rigid-body library.

For random serial chains (1, 2 and 4 links, prismatic and revolute joints, offsets, tilted axes,
full inertia tensors, a payload at the tip), random configurations, joint rates and joint
accelerations and a random wrench on the frame: the frame's accelerations equal Pinocchio's
floating-base solution (its joint-space inertia from CRBA and its bias forces, first six rows
solved for the base with the joints' accelerations given), and the composite inertia about the
CoM, the CoM and the centroidal momentum equal Pinocchio's (ccrba).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qmadrc.blocks import _layout as L
from qmadrc.model import multibody as mb

pin = pytest.importorskip("pinocchio", reason="Pinocchio (pip install 'qmadrc[validation]') is the independent "
                                              "reference for the multibody's dynamics")


def _random_inertia(rng, scale):
    A = rng.normal(size=(3, 3))
    return scale * (A @ A.T + 0.3 * np.eye(3))


def _random_chain(rng, n, payload):
    base = (rng.uniform(0.8, 2.0), rng.normal(scale=0.05, size=3), _random_inertia(rng, 0.01))
    links = []
    for i in range(n):
        ax = rng.normal(size=3)
        links.append(dict(joint="revolute" if rng.random() < 0.6 else "prismatic", axis=ax / np.linalg.norm(ax),
                          origin=rng.normal(scale=0.1, size=3), mass=rng.uniform(0.05, 0.5),
                          com=rng.normal(scale=0.08, size=3), inertia=_random_inertia(rng, 1e-3)))
    tip = rng.normal(scale=0.1, size=3)
    return base, links, tip, (payload if payload else 0.0)


def _ours(base, links, tip, mp, q, qd, qdd):
    n = len(links)
    P = np.zeros(L.SIZE)
    P = mb.pack(P, base, links, tip, [((0.0, 0.0),)] * n, [])
    P[L.CH_Q:L.CH_Q + n] = q
    P[L.CH_QD:L.CH_QD + n] = qd
    P[L.CH_QDD:L.CH_QDD + n] = qdd
    mb.composite(P, mp)
    return P


def _pinocchio(base, links, tip, mp):
    model = pin.Model()
    mb_, cb, Ib = base
    j = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "frame")
    model.appendBodyToJoint(j, pin.Inertia(mb_, np.asarray(cb), np.asarray(Ib)), pin.SE3.Identity())
    parent = j
    for i, lk in enumerate(links):
        jm = (pin.JointModelRevoluteUnaligned(*lk["axis"]) if lk["joint"] == "revolute"
              else pin.JointModelPrismaticUnaligned(*lk["axis"]))
        parent = model.addJoint(parent, jm, pin.SE3(np.eye(3), np.asarray(lk["origin"])), f"j{i}")
        model.appendBodyToJoint(parent, pin.Inertia(lk["mass"], np.asarray(lk["com"]), np.asarray(lk["inertia"])),
                                pin.SE3.Identity())
    if mp:
        model.appendBodyToJoint(parent, pin.Inertia(mp, np.asarray(tip), np.zeros((3, 3))), pin.SE3.Identity())
    return model


def _quat(rng):
    v = rng.normal(size=4)
    return v / np.linalg.norm(v)  # (w, x, y, z)


def _rot(qw, qx, qy, qz):
    return np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
        [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
        [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)]])


def _close(a, b, rel):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.linalg.norm(a - b) <= rel * max(np.linalg.norm(b), 1e-300)


CASES = [(n, seed, payload) for n in (1, 2, 4) for seed in range(6) for payload in (0.0, 0.3)]


@pytest.mark.parametrize("n,seed,payload", CASES)
def test_frame_accelerations_and_centroidal_quantities_equal_pinocchio(n, seed, payload):
    rng = np.random.default_rng(1000 * n + seed + (7 if payload else 0))
    base, links, tip, mp = _random_chain(rng, n, payload)
    q = rng.uniform(-1.5, 1.5, n)
    qd = rng.normal(size=n)
    qdd = rng.normal(size=n)
    quat = _quat(rng)
    R = _rot(*quat)
    pos = rng.normal(size=3)
    v_body = rng.normal(size=3)
    w = rng.normal(size=3)
    f_body = rng.normal(scale=5.0, size=3)  # a wrench on the frame at O, body axes
    n_body = rng.normal(scale=0.5, size=3)
    g = 9.81

    P = _ours(base, links, tip, mp, q, qd, qdd)
    c = P[L.CH_C:L.CH_C + 3]
    f_world = R @ f_body
    tau_G = n_body - np.cross(c, f_body)  # the force at O about G
    acc = mb.accelerations(P, *quat, *w, *f_world, *tau_G, g)
    a_O, dw = np.array(acc[:3]), np.array(acc[3:])

    model = _pinocchio(base, links, tip, mp)
    model.gravity.linear = np.array([0.0, 0.0, -g])
    data = model.createData()
    qp = np.concatenate([pos, quat[[1, 2, 3, 0]], q])
    vp = np.concatenate([v_body, w, qd])
    M = pin.crba(model, data, qp)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(model, data, qp, vp)
    tau_b = np.concatenate([f_body, n_body])
    a_b = np.linalg.solve(M[:6, :6], tau_b - h[:6] - M[:6, 6:] @ qdd)
    # Pinocchio's base acceleration is spatial (body axes): O's classical one adds w x v.
    a_O_ref = R @ (a_b[:3] + np.cross(w, v_body))
    assert _close(a_O, a_O_ref, 1e-10), (a_O, a_O_ref)
    assert _close(dw, a_b[3:], 1e-10), (dw, a_b[3:])

    # Composite inertia about the CoM, the CoM and the centroidal momentum.
    pin.ccrba(model, data, qp, vp)
    com = pin.centerOfMass(model, data, qp, vp)
    m = P[L.M]
    assert math.isclose(m, sum(model.inertias[i].mass for i in range(1, model.njoints)), rel_tol=1e-14)
    assert _close(pos + R @ c, com, 1e-12)
    J_G = mb.sym33(P[L.CH_JG:L.CH_JG + 6])
    assert _close(R @ J_G @ R.T, data.Ig.inertia, 1e-12)
    H = R @ (J_G @ w + P[L.CH_H:L.CH_H + 3])
    v_G = R @ v_body + R @ (np.cross(w, c) + P[L.CH_CD:L.CH_CD + 3])
    assert _close(H, data.hg.angular, 1e-12), (H, data.hg.angular)
    assert _close(m * v_G, data.hg.linear, 1e-12)
    # The inverse and the tip.
    assert _close(mb.sym33(P[L.CH_JGI:L.CH_JGI + 6]) @ J_G, np.eye(3), 1e-12)


@pytest.mark.parametrize("n,seed", [(n, s) for n in (1, 2, 4) for s in range(3)])
def test_rates_of_inertia_and_relative_momentum_are_the_time_derivatives(n, seed):
    """J_G' and h' against a central difference of J_G and h along q(t) = q0 + qd t + qdd t^2 / 2
    (the composite quantities themselves are Pinocchio-checked above)."""
    rng = np.random.default_rng(50 + 10 * n + seed)
    base, links, tip, mp = _random_chain(rng, n, 0.2)
    q0, qd0, qdd = rng.uniform(-1, 1, n), rng.normal(size=n), rng.normal(size=n)

    def at(t):
        return _ours(base, links, tip, mp, q0 + qd0 * t + 0.5 * qdd * t * t, qd0 + qdd * t, qdd)

    dt = 1e-5
    Pp, Pm, P0 = at(dt), at(-dt), at(0.0)
    for val, rate in ((L.CH_JG, L.CH_JGD), (L.CH_H, L.CH_HD), (L.CH_C, L.CH_CD), (L.CH_CD, L.CH_CDD)):
        k = 6 if val == L.CH_JG else 3
        fd = (Pp[val:val + k] - Pm[val:val + k]) / (2 * dt)
        assert _close(P0[rate:rate + k], fd, 1e-7), (val, P0[rate:rate + k], fd)


# --- the rotors' spin-up on the rigid plant: body and rotors exchange angular momentum --------

QUIET = {"wind": False, "drag": False, "ground_effect": False, "ground_contact": False}


def _spin_problem(arm: bool):
    from qmadrc.scenario import Scenario

    change = {"disturbances": QUIET, "vehicle": {"g": 0.0, "Jr": 0.006}, "plant": {"model": "rigid_body", "rotor_reaction": True},
              "initial": {"z": 10.0, "dphi": 0.3, "dtheta": -0.2, "dpsi": 0.5}}
    if arm:
        change["arm"] = {"link": [
            dict(joint="revolute", axis=[1.0, 0.2, 0.0], origin=[0.02, 0.0, -0.05], mass=0.2, com=[0.0, 0.0, -0.1],
                 inertia=[7e-4, 6e-4, 2e-4, 1e-5, 0.0, 2e-5], profile=[[0.0, 0.0], [1.5, 70.0]]),
            dict(joint="prismatic", axis=[0.0, 0.0, -1.0], origin=[0.0, 0.0, -0.2], mass=0.1, com=[0.0, 0.01, 0.0],
                 inertia=[1e-4, 1e-4, 1e-5], tip=[0.0, 0.0, -0.05], profile=[[0.2, 0.0], [1.2, 0.1]])],
            "shape": "minimum_jerk"}
        change["payload"] = [{"mass": 0.2, "grasp_time": 0.0}]
    return Scenario().updated(change).compile().P


@pytest.mark.parametrize("arm", [False, True], ids=["no arm", "2-link arm"])
def test_a_step_of_the_rotors_speed_keeps_the_angular_momentum_of_body_and_rotors(arm):
    """No force and no torque but the rotors' net speed stepping every period (U = 0,
    Omega_r random): the world angular momentum of body, chain and rotors, R (J_G w + h +
    Jr Omega_r e_z), holds to RK4's error; without the spin-up jump it would not (the check
    fails when rigid.spin_up's sign or size is wrong)."""
    from qmadrc.model import rigid

    P = _spin_problem(arm)
    rng = np.random.default_rng(3)
    n = 1500
    U = np.zeros((n, 5))
    U[:, 4] = rng.normal(scale=30.0, size=n)  # Omega_r, rad/s: a new speed every 1 ms
    x0 = np.zeros(12)
    x0[L.Z], x0[L.DPHI], x0[L.DTHETA], x0[L.DPSI] = 10.0, 0.3, -0.2, 0.5
    X, S = rigid.simulate(P, x0, U, 1e-3, substeps=4)
    t = np.arange(n + 1) * 1e-3
    Jr = P[L.JR]
    Om = np.concatenate([[U[0, 4]], U[:, 4]])  # the speed over the period that ends at each row
    H = []
    for k in range(n + 1):
        R = _rot(*S[k, 6:10])
        if arm:
            Hk = rigid.chain_log(P, t[k:k + 1], X[k:k + 1])[0, -6:-3]
        else:
            Hk = R @ (np.diag([P[L.IXX], P[L.IYY], P[L.IZZ]]) @ S[k, 10:13])
        H.append(Hk + R @ np.array([0.0, 0.0, Jr * Om[k]]))
    H = np.array(H)
    jump = Jr * np.abs(np.diff(U[:, 4])).max()
    assert jump > 0.1 * np.linalg.norm(H[0])  # each step is large against the total
    assert np.abs(H - H[0]).max() < 1e-7 * np.linalg.norm(H[0]), np.abs(H - H[0]).max()


# --- the [[arm.link]] keys -----------------------------------------------------------------

def _linked(**change):
    link = dict(joint="revolute", axis=[1.0, 0.0, 0.0], origin=[0.0, 0.0, -0.05], mass=0.2, com=[0.0, 0.0, -0.1],
                inertia=[7e-4, 7e-4, 1e-5], tip=[0.0, 0.0, -0.2], profile=[[0.0, 0.0], [2.0, 45.0]])
    link.update(change.pop("link", {}))
    base = {"plant": {"model": "rigid_body"}, "arm": {"link": [link], "shape": "minimum_jerk"}}
    for k, v in change.items():
        base.setdefault(k, {}).update(v) if isinstance(v, dict) else base.__setitem__(k, v)
    return base


def test_a_chain_round_trips_through_toml_and_logs_its_columns():
    from qmadrc import engine
    from qmadrc.scenario import Scenario

    s = Scenario().updated({**_linked(), "simulation": {"duration": 0.5}})
    assert Scenario.from_toml(s.to_toml()) == s
    assert "[[arm.link]]" in s.to_toml()
    r = engine.run(s.compile(), s)
    for c in ("q1", "com_x", "com_y", "com_z", "H_x", "H_y", "H_z", "tip_x", "tip_y", "tip_z"):
        assert c in r.columns
    tau = r.t[-1] / 2.0  # minimum jerk from 0 to 45 deg over 2 s, in rad in the log
    assert np.isclose(np.degrees(r["q1"][-1]), 45.0 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5), rtol=1e-12)


@pytest.mark.parametrize("change,match", [
    ({"plant": {"model": "paper"}}, r"arm.link .*needs plant.model = \"rigid_body\""),
    ({"arm": {"shape": "linear"}}, r"arm.link\[0\].profile moves with arm.shape = \"linear\""),
    ({"link": {"inertia": [1e-3, 1e-4, 1e-4]}}, r"arm.link\[0\].inertia .* not a rigid body's inertia"),
    ({"link": {"inertia": [1e-3, 1e-3]}}, r"arm.link\[0\].inertia must be \[Ixx, Iyy, Izz\]"),
    ({"link": {"axis": [0.0, 0.0, 0.0]}}, r"arm.link\[0\].axis .* must not be zero"),
    ({"link": {"mass": 0.0}}, r"arm.link\[0\].mass"),
    ({"link": {"joint": "ball"}}, r"arm.link\[0\].joint .* must be one of \['prismatic', 'revolute'\]"),
    ({"link": {"limits": [-30.0, 30.0]}}, r"arm.link\[0\].profile\[1\]\[1\] = 45 deg is outside the joint's limits"),
    ({"link": {"max_speed": 10.0}}, r"peak speed 42.19 deg/s is above arm.link\[0\].max_speed = 10"),
    ({"link": {"colour": "red"}}, r"colour"),
])
def test_bad_chain_keys_are_refused_by_name(change, match):
    from qmadrc.errors import ScenarioError
    from qmadrc.scenario import Scenario

    with pytest.raises(ScenarioError, match=match):
        Scenario().updated(_linked(**change)).compile()


def test_more_than_four_links_are_refused():
    from qmadrc.errors import ScenarioError
    from qmadrc.scenario import Scenario

    s = _linked()
    s["arm"]["link"] = s["arm"]["link"] * 5
    with pytest.raises(ScenarioError, match=r"arm.link has 5 links: at most 4"):
        Scenario().updated(s)

@pytest.mark.parametrize("n,seed", [(n, s) for n in (1, 2, 3, 4) for s in range(3)])
def test_the_drawn_chain_is_pinocchios_forward_kinematics(n, seed):
    """multibody.points (the animation's polyline): every joint frame and the tip where
    Pinocchio's forward kinematics puts them, the frame at rest at the origin; and its last
    point is the tip the plant logs (CH_TIP after update) while the joints move."""
    rng = np.random.default_rng(700 + 10 * n + seed)
    base, links, tip, _ = _random_chain(rng, n, 0.0)
    q = rng.uniform(-2.0, 2.0, n)
    # Each joint moves from a random start to q over [1, 2] s: held at q from t = 2 s on.
    profiles = [((1.0, float(rng.uniform(-2, 2))), (2.0, float(qi))) for qi in q]
    P = mb.pack(np.zeros(L.SIZE), base, links, tip, profiles, [(0.3, 0.0, math.inf)])
    before = P.copy()
    pts = mb.points(P, 2.5)
    assert np.array_equal(P, before, equal_nan=True)  # P untouched
    assert pts.shape == (n + 2, 3) and not pts[0].any()

    model = _pinocchio(base, links, tip, 0.0)
    data = model.createData()
    pin.forwardKinematics(model, data, np.concatenate([np.zeros(3), [0.0, 0.0, 0.0, 1.0], q]))
    ref = [data.oMi[j].translation for j in range(2, n + 2)] + [data.oMi[n + 1].act(np.asarray(tip))]
    assert np.allclose(pts[1:], ref, rtol=0, atol=1e-13), (pts[1:], ref)
    for t in rng.uniform(0.9, 2.1, 5):  # moving, and the tip as the plant writes it
        Q = P.copy()
        mb.update(t, Q)
        assert np.allclose(mb.points(P, t)[-1], Q[L.CH_TIP:L.CH_TIP + 3], rtol=0, atol=1e-14)


def test_the_cli_names_each_link_that_moves(tmp_path, capsys):
    from qmadrc import cli

    assert cli.main(["simulate", "--preset", "revolute_arm_grasp", "--set", "simulation.duration=9", "--no-figures",
                     "--out", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    assert "move link 1" in out and "move link 2" in out and "grasp payload[0]" in out
