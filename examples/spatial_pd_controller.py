"""A controller of your own for a 3-D scene, in Python, for `dualarm validate --controller`.

`SpatialPD`, for a point grasp (a 3-D force per hand): computed-torque PD on the object's pose
with the object's load fed forward through the grasp's pseudo-inverse, a PI loop on the squeeze,
damping of the squeeze rate, and joint damping in each arm's null space. The arms' model
quantities come from the Rust core through the package (`SpatialArm.jacobian`,
`jacobian_dot_times`, `mass_matrix`, `bias`, `passive`), the grasp matrix is written out here
in numpy (the paper's eq. 2 in 3-D). Run it through every level on both plants:

    dualarm validate --scene models/scenes/two_pandas_box_point.json \\
        --scenario models/scenes/two_pandas_box_point_rac.json \\
        --controller examples/spatial_pd_controller.py:SpatialPD --out reports/spatial_pd

The protocol is the planar one with the scene's sizes: constructed with a
`dualarm.spatial.scene_control.SpatialSetup` (the scenario's keys, the scene, the two Rust arms, `dt`);
`step(t, x, v, F) -> tau` with `x = [q_1, q_2, p, quat]` (rad; the object frame's origin, m,
world; its attitude w, x, y, z), `v = [q_dot_1, q_dot_2, v, omega]` (per s; world),
`F = [f_1, f_2]` (the force of each hand on the object, world, N; a rigid grasp gives each
hand's force and moment, 12 values); returns the stacked joint torques (N m).
"""

import numpy as np

from dualarm.spatial.arms import quat_matrix


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _exp(r):
    """Rotation matrix of rotation vector ``r`` (Rodrigues)."""
    th = np.linalg.norm(r)
    if th < 1e-12:
        return np.eye(3) + _skew(r)
    k = _skew(r / th)
    return np.eye(3) + np.sin(th) * k + (1.0 - np.cos(th)) * k @ k


def _log(rm):
    """Rotation vector of rotation matrix ``rm``."""
    c = np.clip((np.trace(rm) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(c)
    v = np.array([rm[2, 1] - rm[1, 2], rm[0, 2] - rm[2, 0], rm[1, 0] - rm[0, 1]]) / 2.0
    return v if th < 1e-9 else v * th / np.sin(th)


def _quintic(t, t0, t1):
    """Rest-to-rest quintic 0 -> 1 over [t0, t1]: value, rate, acceleration."""
    if t1 <= t0:
        return (1.0, 0.0, 0.0) if t >= t1 else (0.0, 0.0, 0.0)
    T = t1 - t0
    u = min(max((t - t0) / T, 0.0), 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    sd = 30 * u**2 * (1 - u) ** 2 / T
    sdd = 60 * u * (1 - u) * (1 - 2 * u) / T**2
    return s, sd, sdd


class SpatialPD:
    """Object PD + load feedforward + squeeze PI and damping, arms' dynamics compensated."""

    K_p, K_d = 100.0, 20.0  # object pose PD, 1/s^2 and 1/s
    K_fp, K_fi = 0.5, 5.0  # squeeze PI, 1 and 1/s
    K_squeeze = 10.0  # damping of the squeeze rate, 1/s
    K_null = 10.0  # joint damping in the null space, 1/s

    def __init__(self, setup):
        if setup.wrench != 6:
            raise ValueError("SpatialPD is written for a point grasp (a 3-D force per hand)")
        sc = setup.scene
        self.arms, self.n = setup.arms, setup.joints
        self.g = np.asarray(sc.gravity, float)
        # the object with its pads (they ride on it) as one body: mass, centre of mass and
        # inertia about it, object frame
        d = [np.asarray(p, float) for p in sc.pad_pos]
        mp = list(sc.pad_mass)
        self.mass = sc.mass + sum(mp)
        self.com = sum(m * p for m, p in zip(mp, d, strict=True)) / self.mass
        inertia = np.asarray(sc.inertia, float) + sc.mass * _shift(-self.com)
        for m, p, ip in zip(mp, d, sc.pad_inertia, strict=True):
            inertia += np.asarray(ip, float) + m * _shift(p - self.com)
        self.inertia = inertia
        self.d = d
        self.p0, self.r0 = np.asarray(sc.pos, float), quat_matrix(sc.quat)
        traj = setup.scenario["trajectory"]
        if "waypoints" in traj:
            raise ValueError("SpatialPD follows the lift-and-turn shorthand, not waypoints")
        self.lift, self.turn = np.asarray(traj["lift"], float), np.asarray(traj["turn"], float)
        self.t0, self.t1 = float(traj["start"]), float(traj["end"])
        internal = setup.scenario["internal"]
        self.setpoint, self.ramp = float(internal["setpoint"][0]), float(internal["ramp"])
        self.dt = setup.dt
        self.reset()

    def reset(self):
        self.int_f = 0.0

    def step(self, t, x, v, F):  # noqa: N803 -- the protocol's names
        n1, n2 = self.n
        n = n1 + n2
        q, qd = x[:n], v[:n]
        p, r = x[n : n + 3], quat_matrix(x[n + 3 :])
        vel, om = v[n : n + 3], v[n + 3 :]
        # the reference pose, twist and acceleration of the object frame
        s, sd, sdd = _quintic(t, self.t0, self.t1)
        p_d, v_d, a_d = self.p0 + s * self.lift, sd * self.lift, sdd * self.lift
        r_d, w_d, al_d = _exp(s * self.turn) @ self.r0, sd * self.turn, sdd * self.turn
        acc = a_d + self.K_d * (v_d - vel) + self.K_p * (p_d - p)
        alpha = al_d + self.K_d * (w_d - om) + self.K_p * _log(r_d @ r.T)
        # the wrench the hands must apply about the object frame's origin (Newton-Euler at the
        # centre of mass c)
        c = r @ self.com
        a_c = acc + np.cross(alpha, c) + np.cross(om, np.cross(om, c))
        i_w = r @ self.inertia @ r.T
        force = self.mass * (a_c - self.g)
        moment = i_w @ alpha + np.cross(om, i_w @ om) + np.cross(c, force)
        # the grasp: W (6 x 6) and the squeeze direction e (hand 1 toward hand 2)
        ri = [r @ di for di in self.d]
        w = np.block([[np.eye(3), np.eye(3)], [_skew(ri[0]), _skew(ri[1])]])
        e = (ri[1] - ri[0]) / np.linalg.norm(ri[1] - ri[0])
        b = np.r_[e, -e] / np.sqrt(2.0)  # unit internal direction (W b = 0)
        # the squeeze: measured, PI toward the ramped setpoint (f_1 = c e, f_2 = -c e)
        v_id = self.setpoint * _quintic(t, 0.0, self.ramp)[0]
        v_i = (e @ F[:3] - e @ F[3:]) / 2.0
        err = v_id - v_i
        self.int_f += err * self.dt
        v_cmd = v_id + self.K_fp * err + self.K_fi * self.int_f
        f_hands = np.linalg.pinv(w) @ np.r_[force, moment] + np.r_[e, -e] * v_cmd
        # each hand's acceleration as a point of the object, with the squeeze rate damped
        acc_h = [acc + np.cross(alpha, rr) + np.cross(om, np.cross(om, rr)) for rr in ri]
        jac = [a.jacobian(qq)[:3] for a, qq in zip(self.arms, (q[:n1], q[n1:]), strict=True)]
        p_dot = np.concatenate([jac[0] @ qd[:n1], jac[1] @ qd[n1:]])
        squeeze = b * (b @ p_dot)
        tau = np.zeros(n)
        for i, (arm, o) in enumerate(((self.arms[0], 0), (self.arms[1], n1))):
            qi, qdi, j = q[o : o + arm.n], qd[o : o + arm.n], jac[i]
            jp = np.linalg.pinv(j)
            target = acc_h[i] - self.K_squeeze * squeeze[3 * i : 3 * i + 3]
            qdd = jp @ (target - arm.jacobian_dot_times(qi, qdi)[:3])
            qdd -= (np.eye(arm.n) - jp @ j) @ (self.K_null * qdi)
            tau[o : o + arm.n] = (
                arm.mass_matrix(qi) @ qdd
                + arm.bias(qi, qdi)
                - arm.passive(qi, qdi)
                + j.T @ f_hands[3 * i : 3 * i + 3]
            )
        return tau


def _shift(p):
    """Parallel-axis term of a unit mass at ``p``: ``|p|^2 I - p p^T``."""
    return (p @ p) * np.eye(3) - np.outer(p, p)
