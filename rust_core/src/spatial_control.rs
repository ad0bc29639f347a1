//! The paper's two controllers in 3-D, for two or more spatial arms ([`crate::spatial`]) holding one
//! object ([`crate::spatial_object`]) in the scene of [`crate::spatial_plant`]: RAC with PI
//! control of every internal component (eq. 12) and impedance control in three subspaces (eq.
//! 17), with null motion toward maximal manipulability where an arm is redundant (`r = n - m >
//! 0`).
//!
//! Conventions (those of [`crate::spatial_object`]): world frame; an arm's task coordinates are
//! its hand's, `m = 6` for a rigid grasp (the hand's velocity `[v; omega] = J q_dot`, linear
//! over angular) and `m = 3` for a point grasp (the hand point's velocity, the translational
//! rows of `J`); `F` (6 or 12) is the wrench each hand applies **on the object**, the moment
//! about the hand's pad origin (a wrist sensor's reading carried to the grasp point), so eq. 1
//! reads `tau = M q_dd + h - tau_passive + J^T F`. The object's pose in a [`SpatialMeasurement`]
//! is the object frame's; the controller works at the centre of mass of the object with its pads
//! (the scene's composite body), converting the measurement and the reference there.
//!
//! Shared per period: [`crate::spatial_kinematics::SpatialKinematics`] (its module doc gives the
//! quantities and the common frame of the torques):
//!
//! ```text
//! tau_i = M_i [R(JR)^-1 (p_dd_i - J_dot q_dot_i) + N(ZN)^-1 (n_dd_i - Z_dot q_dot_i)] + h_i
//!         - tau_passive,i + J_i^T F_cmd,i
//! ```
//!
//! **RAC** ([`SpatialRac`]):
//! ```text
//! e = [p_d - p; log(q_d q^-1)] (m; rad, world: crate::spatial_object::orientation_error)
//! e_dot = V_d - V,  a = V_dot_d + K_d e_dot + K_p e + K_i int e
//! p_dd = J_o a + J_o_dot V - K_dI P_B J q_dot        (P_B = B (B^T B)^-1 B^T; squeeze damping)
//! V_cmd = V_Id + K_fp (V_Id - V_I) + K_fi int (V_Id - V_I),   V_I = (B^T B)^-1 B^T F
//! F_cmd = B V_cmd + W^+ [m (a_d - g); I_w alpha_d + omega x I_w omega]
//! n_dd = n_dd_d + K_null e_n_dot + K_null_i int e_n_dot
//! ```
//! The point grasp's uncontrolled axis (rotation about the line through the hands) is taken
//! out of the task: `J_o` annihilates it, so its error drives nothing, and the pose error
//! reported for it ([`SpatialDiagnostics::pose_error`]) keeps it (see
//! [`SpatialKinematics::uncontrolled`]).
//!
//! **Impedance** ([`SpatialImpedance`]), with the hands' pose errors `e` (per hand `[x_d - x;
//! log(R_d R^T)]`, or the position alone for a point grasp), the desired hand poses those of the
//! desired object pose pushed by the grasp compliance under the wrench the desired motion needs
//! (`x_d = x_pad,d + f_d,i / k_lin`, `R_d = exp(n_d,i / k_rot) R_pad,d` with
//! `[f_d; n_d] = B V_Id + W^+ L_d` at the desired pose, `L_d` RAC's load; switch `load_push`),
//! so that the internal force settles at its setpoint and the object does not hang by its
//! weight's deflection:
//! ```text
//! p_dd = P_B p_dd_d + B (B^T B)^-1 [b_i B^T e_dot + k_i B^T e + g (f_Id - f_I)] / m_i
//!      + P_O [p_dd_d + (b_o e_dot + k_o e) / m_o]          (P_O = I - P_B: the object's motion)
//! n_dd = n_dd_d + b_null e_n_dot,   F_cmd = F (the measured wrench: the load fed forward)
//! ```
//!
//! Null motion (both): `n_dot = Z q_dot`, desired `n_dot_d = kappa Z grad w`, `n_dd_d = kappa
//! (Z_dot grad w + Z H_w q_dot)`.
//!
//! A step allocates nothing (every buffer is sized at construction), and a refused step (a
//! wrongly sized or non-finite measurement, non-finite torques) leaves the torques and the
//! integral states as they were.

use nalgebra::{DMatrix, Matrix3, UnitQuaternion, Vector3, Vector6};

use crate::error::{check_len, Error, Result};
use crate::signals::Controller;
pub use crate::signals::{SpatialDiagnostics, SpatialMeasurement};
pub use crate::spatial_kinematics::{SpatialKinematics, MAX_INTERNAL};
use crate::spatial_object::{orientation_error, Pose, MAX_HANDS};
use crate::spatial_plant::SpatialScene;
use crate::spatial_scenario::singular_options;
pub use crate::spatial_scenario::{
    SingularSettings, SpatialControllerParams, SpatialImpedanceGains, SpatialRacGains,
    SpatialScenario,
};
pub use crate::trajectory::{
    quintic, InternalSetpoint, SpatialPath, SpatialRef, SpatialTrajectory, SpatialWaypoint,
};

impl SpatialMeasurement {
    /// A measurement of `n` joints in all and a wrench of `nf` entries, every entry zero and
    /// the object at the world frame (the buffer a plant's measurement fills).
    pub fn zeros(n: usize, nf: usize) -> SpatialMeasurement {
        SpatialMeasurement {
            q: vec![0.0; n],
            qd: vec![0.0; n],
            pose: Pose::identity(),
            twist: Vector6::zeros(),
            f: vec![0.0; nf],
            t: 0.0,
        }
    }
}

impl SpatialDiagnostics {
    /// Zeros sized for `kin`.
    pub fn zeros(kin: &SpatialKinematics) -> SpatialDiagnostics {
        let held = if kin.body.grasp.has_moment() { 6 } else { 3 };
        SpatialDiagnostics::sized(kin.nb, kin.r_total(), held, kin.arms())
    }
}

/// A joint-torque controller of the spatial arms: the loop's [`Controller`] of 3-D
/// signals, with the workspace it shares.
pub trait SpatialController: Controller<SpatialMeasurement, SpatialDiagnostics> {
    /// The shared workspace (sizes, the object model).
    fn kinematics(&self) -> &SpatialKinematics;
}

/// The diagnostics of a step for a controller that computes none itself (a user's own, from
/// Python): what the built-in controllers report, from the measurement and the scenario alone.
/// `V_I` from the sensed wrench, `V_Id` the scenario's ramped setpoint, the pose error against
/// the scenario's trajectory from `pose0`, the null velocities `Z q_dot` and `kappa Z grad w`
/// with the scenario's `kappa`, each arm's manipulability and fallback flag: equal to the
/// built-in controllers' for the same measurement (tested), so a user's trace has every field.
#[derive(Debug, Clone)]
pub struct SpatialObserver {
    /// Shared workspace (sizes, the object model), updated at each measurement.
    pub kin: SpatialKinematics,
    refs: SpatialReferences,
    kappa: f64,
    ndd: Vec<f64>,
}

/// The reference signals of a 3-D scenario (the planar [`crate::control::References`]'s
/// twin): the object frame's trajectory from its initial pose, and the internal setpoint.
#[derive(Debug, Clone)]
pub struct SpatialReferences {
    traj: SpatialPath,
    internal: InternalSetpoint,
    pose0: Pose,
}

impl SpatialReferences {
    /// Scenario `s`'s references, the trajectory from the object frame's pose `pose0`.
    pub fn new(s: &SpatialScenario, pose0: Pose) -> Result<SpatialReferences> {
        let traj = s
            .trajectory
            .path()
            .map_err(|(key, value, reason)| Error::Model {
                file: if s.name.is_empty() {
                    "scenario".into()
                } else {
                    s.name.clone()
                },
                path: format!("trajectory.{key}")
                    .trim_end_matches('.')
                    .to_string(),
                value,
                reason,
            })?;
        Ok(SpatialReferences {
            traj,
            internal: s.internal.clone(),
            pose0,
        })
    }

    /// The object frame's desired pose, twist `[v; omega]` and its rate at `t` (s): world
    /// frame, m, rad, per s (`docs/equations.md`, "The controllers in 3-D").
    pub fn object(&self, t: f64) -> SpatialRef {
        self.traj.eval(&self.pose0, t)
    }

    /// Internal component `c`'s setpoint at `t` (N or N m).
    pub fn internal(&self, c: usize, t: f64) -> f64 {
        self.internal.eval(c, t)
    }
}

impl SpatialObserver {
    /// The observer of scenario `s` on the model `scene`, the trajectory from `pose0`.
    pub fn new(scene: &SpatialScene, s: &SpatialScenario, pose0: Pose) -> Result<SpatialObserver> {
        s.check_grasp(&scene.body, "scenario")?;
        let kin = SpatialKinematics::new(scene, singular_options(s));
        let kappa = match &s.controller {
            SpatialControllerParams::Rac(g) => g.kappa,
            SpatialControllerParams::Impedance(g) => g.kappa,
        };
        Ok(SpatialObserver {
            ndd: vec![0.0; kin.r_total()],
            refs: SpatialReferences::new(s, pose0)?,
            kappa,
            kin,
        })
    }

    /// The diagnostics at `meas` into `diag` (struct doc); an error for a measurement of the
    /// wrong size or not finite (as the controllers' `step`).
    pub fn observe(
        &mut self,
        meas: &SpatialMeasurement,
        diag: &mut SpatialDiagnostics,
    ) -> Result<()> {
        self.kin.update(meas, self.kappa)?;
        let k = &self.kin;
        let rf = self.refs.object(meas.t);
        k.internal_coords(&meas.f, &mut diag.v_i);
        for c in 0..k.nb {
            diag.v_id[c] = self.refs.internal(c, meas.t);
        }
        diag.pose_error = SpatialKinematics::pose_error(meas, &rf);
        k.null_terms(
            &meas.qd,
            self.kappa,
            &mut diag.n_dot,
            &mut diag.n_dot_d,
            &mut self.ndd,
        );
        diag.record_arms(&k.w, &k.dec);
        Ok(())
    }
}

/// The controller `s` names, on the model `scene`, the object's initial pose `pose0` (the
/// object frame's: the trajectory starts there).
pub fn controller(
    scene: &SpatialScene,
    s: &SpatialScenario,
    pose0: Pose,
) -> Result<Box<dyn SpatialController + Send + Sync>> {
    s.check_grasp(&scene.body, "scenario")?;
    Ok(match &s.controller {
        SpatialControllerParams::Rac(g) => Box::new(SpatialRac::new(scene, s, *g, pose0)?),
        SpatialControllerParams::Impedance(g) => {
            Box::new(SpatialImpedance::new(scene, s, *g, pose0)?)
        }
    })
}

/// Shared per-controller storage.
#[derive(Debug, Clone)]
struct Scratch {
    pdd: Vec<f64>,
    tmp: Vec<f64>,
    fcmd: Vec<f64>,
    nn: Vec<f64>,
    ndd_d: Vec<f64>,
    tau: Vec<f64>,
}

impl Scratch {
    fn new(kin: &SpatialKinematics) -> Scratch {
        let k = kin.body.wrench_len();
        let r = kin.r_total();
        Scratch {
            pdd: vec![0.0; k],
            tmp: vec![0.0; k],
            fcmd: vec![0.0; k],
            nn: vec![0.0; r],
            ndd_d: vec![0.0; r],
            tau: vec![0.0; kin.n_total()],
        }
    }
}

/// RAC in 3-D (eq. 12; module doc).
#[derive(Debug, Clone)]
pub struct SpatialRac {
    /// Gains.
    pub gains: SpatialRacGains,
    /// Shared workspace.
    pub kin: SpatialKinematics,
    refs: SpatialReferences,
    dt: f64,
    int_e: [f64; 6],
    int_f: Vec<f64>,
    int_n: Vec<f64>,
    saved: ([f64; 6], Vec<f64>, Vec<f64>),
    sc: Scratch,
}

impl SpatialRac {
    /// RAC on the model `scene` for scenario `s` with `gains`, the trajectory starting at the
    /// object frame's pose `pose0`.
    pub fn new(
        scene: &SpatialScene,
        s: &SpatialScenario,
        gains: SpatialRacGains,
        pose0: Pose,
    ) -> Result<SpatialRac> {
        let kin = SpatialKinematics::new(scene, singular_options(s));
        let r = kin.r_total();
        Ok(SpatialRac {
            gains,
            refs: SpatialReferences::new(s, pose0)?,
            dt: s.dt,
            int_e: [0.0; 6],
            int_f: vec![0.0; kin.nb],
            int_n: vec![0.0; r],
            saved: ([0.0; 6], vec![0.0; kin.nb], vec![0.0; r]),
            sc: Scratch::new(&kin),
            kin,
        })
    }

    fn step_inner(
        &mut self,
        meas: &SpatialMeasurement,
        tau: &mut [f64],
        diag: &mut SpatialDiagnostics,
    ) -> Result<()> {
        let g = self.gains;
        self.kin.update(meas, g.kappa)?;
        let k = &self.kin;
        let (m2, nb, dt) = (k.body.wrench_len(), k.nb, self.dt);
        let rf = self.refs.object(meas.t);
        let (pose_d, tw_d, acc_d) = k.reference_at_com(&rf);

        // internal wrench: PI on V_Id - V_I
        k.internal_coords(&meas.f, &mut diag.v_i);
        let mut vcmd = [0.0; MAX_INTERNAL];
        for c in 0..nb {
            let vid = self.refs.internal(c, meas.t);
            diag.v_id[c] = vid;
            self.int_f[c] += (vid - diag.v_i[c]) * dt;
            vcmd[c] = vid + g.kfp * (vid - diag.v_i[c]) + g.kfi * self.int_f[c];
        }
        let load = k.load(&acc_d, &k.twist);
        k.b_times(&vcmd[..nb], &mut self.sc.fcmd);
        for r in 0..m2 {
            self.sc.fcmd[r] += (0..6).map(|c| k.wpinv[(r, c)] * load[c]).sum::<f64>();
        }

        // the pose loop at the centre of mass
        let ep = pose_d.p - k.pose.p;
        let eo = orientation_error(&pose_d.q, &k.pose.q);
        let e = [ep[0], ep[1], ep[2], eo[0], eo[1], eo[2]];
        let mut acc = Vector6::zeros();
        for c in 0..6 {
            let edot = tw_d[c] - k.twist[c];
            self.int_e[c] += e[c] * dt;
            acc[c] = acc_d[c] + g.kd * edot + g.kp * e[c] + g.ki * self.int_e[c];
        }
        diag.pose_error = SpatialKinematics::pose_error(meas, &rf);
        k.hand_acc(&acc, &mut self.sc.pdd);
        // squeeze damping: - K_dI P_B J q_dot
        let mut coef = [0.0; MAX_INTERNAL];
        k.internal_coords(&k.pdot, &mut coef);
        k.b_times(&coef[..nb], &mut self.sc.tmp);
        for r in 0..m2 {
            self.sc.pdd[r] -= g.kdi * self.sc.tmp[r];
        }

        // null motion
        let nr = self.int_n.len();
        k.null_terms(
            &meas.qd,
            g.kappa,
            &mut diag.n_dot,
            &mut diag.n_dot_d,
            &mut self.sc.ndd_d,
        );
        for j in 0..nr {
            let en = diag.n_dot_d[j] - diag.n_dot[j];
            self.int_n[j] += en * dt;
            self.sc.nn[j] = self.sc.ndd_d[j] + g.knull * en + g.knull_i * self.int_n[j];
        }
        let sc = &mut self.sc;
        k.assemble(&meas.qd, &sc.pdd, &sc.nn, &sc.fcmd, &mut sc.tau);
        diag.finish_step(&k.w, &k.dec, &sc.tau, tau)
    }
}

/// The unit quaternion of a rotation matrix.
fn rot_quat(r: &Matrix3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(*r))
}

impl Controller<SpatialMeasurement, SpatialDiagnostics> for SpatialRac {
    fn reset(&mut self) {
        self.int_e = [0.0; 6];
        self.int_f.fill(0.0);
        self.int_n.fill(0.0);
    }

    fn step(
        &mut self,
        meas: &SpatialMeasurement,
        tau: &mut [f64],
        diag: &mut SpatialDiagnostics,
    ) -> Result<()> {
        check_len("tau", tau, self.kin.n_total())?;
        self.saved.0 = self.int_e;
        self.saved.1.copy_from_slice(&self.int_f);
        self.saved.2.copy_from_slice(&self.int_n);
        let r = self.step_inner(meas, tau, diag);
        if r.is_err() {
            self.int_e = self.saved.0;
            self.int_f.copy_from_slice(&self.saved.1);
            self.int_n.copy_from_slice(&self.saved.2);
        }
        r
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

impl SpatialController for SpatialRac {
    fn kinematics(&self) -> &SpatialKinematics {
        &self.kin
    }
}

/// Impedance control in 3-D (eq. 17; module doc).
#[derive(Debug, Clone)]
pub struct SpatialImpedance {
    /// Gains.
    pub gains: SpatialImpedanceGains,
    /// Shared workspace.
    pub kin: SpatialKinematics,
    refs: SpatialReferences,
    dt: f64,
    sc: Scratch,
    e: Vec<f64>,
    edot: Vec<f64>,
    pdd_d: Vec<f64>,
    vel_d: Vec<f64>,
    wd: DMatrix<f64>,
    wpd: DMatrix<f64>,
}

impl SpatialImpedance {
    /// Impedance control on the model `scene` for scenario `s` with `gains`, the trajectory
    /// starting at `pose0`.
    pub fn new(
        scene: &SpatialScene,
        s: &SpatialScenario,
        gains: SpatialImpedanceGains,
        pose0: Pose,
    ) -> Result<SpatialImpedance> {
        let kin = SpatialKinematics::new(scene, singular_options(s));
        let k = kin.body.wrench_len();
        Ok(SpatialImpedance {
            gains,
            refs: SpatialReferences::new(s, pose0)?,
            dt: s.dt,
            sc: Scratch::new(&kin),
            e: vec![0.0; k],
            edot: vec![0.0; k],
            pdd_d: vec![0.0; k],
            vel_d: vec![0.0; k],
            wd: DMatrix::zeros(6, k),
            wpd: DMatrix::zeros(k, 6),
            kin,
        })
    }

    fn step_inner(
        &mut self,
        meas: &SpatialMeasurement,
        tau: &mut [f64],
        diag: &mut SpatialDiagnostics,
    ) -> Result<()> {
        let g = self.gains;
        self.kin.update(meas, g.kappa)?;
        let k = &self.kin;
        let (m, nb) = (k.m, k.nb);
        let m2 = k.body.wrench_len();
        let rf = self.refs.object(meas.t);
        let (pose_d, tw_d, acc_d) = k.reference_at_com(&rf);
        diag.pose_error = SpatialKinematics::pose_error(meas, &rf);
        k.internal_coords(&meas.f, &mut diag.v_i);
        let mut vid = [0.0; MAX_INTERNAL];
        for (c, v) in vid.iter_mut().enumerate().take(nb) {
            *v = self.refs.internal(c, meas.t);
            diag.v_id[c] = *v;
        }

        // the desired hand poses: the pads at the desired object pose, pushed by the
        // compliance under the desired internal wrench B V_Id (evaluated at the desired pose)
        let mut f_d = [0.0; 6 * MAX_HANDS];
        {
            // the wrench the hands apply at the desired motion, B V_Id + W^+ L_d, at the
            // desired pose: B's blocks (directions fixed in the object) turned there from the
            // measured pose, W^+ evaluated there (the load L_d is a world wrench: turning it
            // with the object would tilt the weight's support by whatever the object is off,
            // e.g. a point grasp's free spin about the line through the hands)
            let load = if g.load_push {
                k.load(&acc_d, &tw_d)
            } else {
                [0.0; 6]
            };
            let r_rel = pose_d.q * k.pose.q.inverse();
            for r in 0..m2 {
                f_d[r] = (0..nb).map(|c| k.b[(r, c)] * vid[c]).sum::<f64>();
            }
            for i in 0..k.arms() {
                let lin = r_rel * Vector3::new(f_d[i * m], f_d[i * m + 1], f_d[i * m + 2]);
                f_d[i * m..i * m + 3].copy_from_slice(lin.as_slice());
                if k.body.grasp.has_moment() {
                    let ang = r_rel * Vector3::new(f_d[i * m + 3], f_d[i * m + 4], f_d[i * m + 5]);
                    f_d[i * m + 3..i * m + 6].copy_from_slice(ang.as_slice());
                }
            }
            if g.load_push {
                k.body.grasp_matrix(&pose_d, &mut self.wd)?;
                k.body.grasp_pinv(&pose_d, &self.wd, &mut self.wpd)?;
                for r in 0..m2 {
                    f_d[r] += (0..6).map(|c| self.wpd[(r, c)] * load[c]).sum::<f64>();
                }
            }
        }
        let r_od = pose_d.q.to_rotation_matrix();
        for i in 0..k.arms() {
            let t = &k.terms[i];
            let (kl, kr) = k.stiffness[i];
            let fd = Vector3::new(f_d[i * m], f_d[i * m + 1], f_d[i * m + 2]);
            let xd = k.body.hand_point(&pose_d, i) + fd / kl;
            let ex = xd - t.hand_pos;
            for c in 0..3 {
                self.e[i * m + c] = ex[c];
            }
            if k.body.grasp.has_moment() {
                let nd = Vector3::new(f_d[i * m + 3], f_d[i * m + 4], f_d[i * m + 5]);
                let rd = UnitQuaternion::from_scaled_axis(nd / kr)
                    * rot_quat(&(r_od.matrix() * k.pad_rot[i]));
                let rh = rot_quat(&t.hand_rot);
                let eo = orientation_error(&rd, &rh);
                for c in 0..3 {
                    self.e[i * m + 3 + c] = eo[c];
                }
            }
        }
        // desired hand velocities and accelerations: J_o V_d, J_o a_d + J_o_dot V_d (at the
        // measured pose)
        k.hand_vel(&tw_d, &mut self.vel_d);
        for r in 0..m2 {
            self.edot[r] = self.vel_d[r] - k.pdot[r];
        }
        k.hand_acc(&acc_d, &mut self.pdd_d);

        // internal subspace
        let (mut ei, mut edi, mut fi) = (
            [0.0; MAX_INTERNAL],
            [0.0; MAX_INTERNAL],
            [0.0; MAX_INTERNAL],
        );
        k.b_transpose(&self.e, &mut ei);
        k.b_transpose(&self.edot, &mut edi);
        k.internal_coords(&self.pdd_d, &mut fi); // (B^T B)^-1 B^T pdd_d
        let mut y = [0.0; MAX_INTERNAL];
        for c in 0..nb {
            let s = g.b_i * edi[c] + g.k_i * ei[c] + g.g * (vid[c] - diag.v_i[c]);
            // (B^T B)^-1 (...) / m_i
            y[c] = s / g.m_i;
        }
        let mut yi = [0.0; MAX_INTERNAL];
        for (r, o) in yi.iter_mut().enumerate().take(nb) {
            *o = fi[r] + (0..nb).map(|c| k.btb_inv[(r, c)] * y[c]).sum::<f64>();
        }
        k.b_times(&yi[..nb], &mut self.sc.pdd);
        // object subspace: P_O x with P_O = I - P_B
        for r in 0..m2 {
            self.sc.tmp[r] = self.pdd_d[r] + (g.b_o * self.edot[r] + g.k_o * self.e[r]) / g.m_o;
        }
        let mut coef = [0.0; MAX_INTERNAL];
        k.internal_coords(&self.sc.tmp, &mut coef);
        let mut proj = [0.0; 6 * MAX_HANDS];
        k.b_times(&coef[..nb], &mut proj[..m2]);
        for r in 0..m2 {
            self.sc.pdd[r] += self.sc.tmp[r] - proj[r];
        }
        // null motion
        let nr = self.sc.nn.len();
        k.null_terms(
            &meas.qd,
            g.kappa,
            &mut diag.n_dot,
            &mut diag.n_dot_d,
            &mut self.sc.ndd_d,
        );
        for j in 0..nr {
            self.sc.nn[j] = self.sc.ndd_d[j] + g.b_null * (diag.n_dot_d[j] - diag.n_dot[j]);
        }
        let sc = &mut self.sc;
        k.assemble(&meas.qd, &sc.pdd, &sc.nn, &meas.f, &mut sc.tau);
        diag.finish_step(&k.w, &k.dec, &sc.tau, tau)
    }
}

impl Controller<SpatialMeasurement, SpatialDiagnostics> for SpatialImpedance {
    fn reset(&mut self) {}

    fn step(
        &mut self,
        meas: &SpatialMeasurement,
        tau: &mut [f64],
        diag: &mut SpatialDiagnostics,
    ) -> Result<()> {
        check_len("tau", tau, self.kin.n_total())?;
        self.step_inner(meas, tau, diag)
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

impl SpatialController for SpatialImpedance {
    fn kinematics(&self) -> &SpatialKinematics {
        &self.kin
    }
}
