"""A controller of your own, in Python, for `dualarm validate --controller`.

`PDInternalForce`: computed-torque PD on the object pose with a PI loop on the internal
(squeeze) force and damping of the squeeze rate, for the point grasp. Every model quantity
comes from the Rust core through the package (`Arm.jacobian`, `Arm.mass_matrix`,
`Object.grasp_pinv`, `Object.internal_basis` ...); the controller itself is the ~40 lines of
`step`. Run it through every check on both plants:

    dualarm validate --scenario models/paper_rac.json --variant pads \\
        --controller examples/pd_controller.py:PDInternalForce

Its gains are tuned on the paper's model: it passes the paper scenario, and `dualarm sweep
--controller` shows where it stops holding (with 3x softer pads its squeeze settles too slowly).

The protocol: constructed with the `dualarm.Scenario`; `step(t, x, v, F) -> tau` with
`x = [q_1, q_2, phi]`, `v = [q_dot_1, q_dot_2, phi_dot]`, `F = [f1x, f1y, f2x, f2y]` (force of
each arm on the object, world frame, N); returns the stacked joint torques (N m). `reset()` is
called before each run.
"""

import numpy as np


class PDInternalForce:
    """Object-space PD + internal-force PI + squeeze damping, with the arms' dynamics
    compensated (M q_dd + h) and joint damping in each arm's null space."""

    K_p, K_d = 140.0, 70.0  # object pose PD, 1/s^2 and 1/s
    K_fp, K_fi = 0.5, 30.0  # internal force PI, 1 and 1/s
    K_squeeze = 90.0  # damping of the squeeze rate, 1/s
    K_null = 20.0  # joint damping in the null space, 1/s

    def __init__(self, scenario):
        self.s = scenario
        self.model = scenario.model
        self.arms = self.model.arms
        self.obj = self.model.object
        self.pad = self.model.contact["pad_mass"]
        self.v_id = np.asarray(scenario.v_id, dtype=float)
        self.dt = scenario.dt
        self.reset()

    def reset(self):
        self.int_f = np.zeros_like(self.v_id)

    def step(self, t, x, v, F):
        n1 = self.arms[0].n
        n = n1 + self.arms[1].n
        q, qd, phi, phid = x[:n], v[:n], x[n:], v[n:]
        th = phi[2]
        arms = self._arms(n1)
        jac = [a.jacobian(q[o : o + a.n]) for a, o in arms]
        p_dot = np.concatenate([jac[i] @ qd[o : o + a.n] for i, (a, o) in enumerate(arms)])
        # the object's rate as the tips see it, (W^+)^T p_dot: the pads' own oscillation
        # then does not feed back into the pose loop
        phid_tips = self.obj.grasp_pinv(th).T @ p_dot
        pose_d, vel_d, acc_d = self.s.object_reference(t)
        e = pose_d - phi
        e[2] = (e[2] + np.pi) % (2 * np.pi) - np.pi
        acc = acc_d + self.K_d * (vel_d - phid_tips) + self.K_p * e
        b = self.obj.internal_basis(th)  # 4 x 1
        v_i = np.linalg.lstsq(b, F, rcond=None)[0]  # (B^T B)^-1 B^T F
        err = self.v_id - v_i
        self.int_f += err * self.dt
        v_cmd = self.v_id + self.K_fp * err + self.K_fi * self.int_f
        wrench = np.array(
            [self.obj.mass * acc[0], self.obj.mass * acc[1], self.obj.inertia * acc[2]]
        )
        f_obj = self.obj.grasp_pinv(th) @ wrench + b @ v_cmd  # force of each arm on the object
        p_dd = (
            self.obj.contact_jacobian(th) @ acc + self.obj.contact_jacobian_dot(th, phid[2]) @ phid
        )
        proj = b @ np.linalg.lstsq(b, p_dot, rcond=None)[0]
        p_dd -= self.K_squeeze * proj  # damp the squeeze rate
        tau = np.zeros(n)
        for i, (arm, o) in enumerate(arms):
            qi, qdi, j = q[o : o + arm.n], qd[o : o + arm.n], jac[i]
            jp = np.linalg.pinv(j)
            qdd = jp @ (p_dd[2 * i : 2 * i + 2] - arm.jdot_qdot(qi, qdi))
            qdd -= (np.eye(arm.n) - jp @ j) @ (self.K_null * qdi)
            tau[o : o + arm.n] = (
                arm.mass_matrix(qi, self.pad) @ qdd
                + arm.bias(qi, qdi, self.pad)
                + j.T @ f_obj[2 * i : 2 * i + 2]
            )
        return tau

    def _arms(self, n1):
        return [(self.arms[0], 0), (self.arms[1], n1)]
