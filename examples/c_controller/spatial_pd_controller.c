/*
 * spatial_pd_controller.c: examples/spatial_pd_controller.py's SpatialPD in C11, as a compiled
 * controller library (the C ABI of include/dualarm_controller.h) for a 3-D scene.
 *
 * Computed-torque PD on the object's pose with the object's load fed forward through the
 * grasp's pseudo-inverse, a PI loop on the squeeze, damping of the squeeze rate and joint
 * damping in each arm's null space, for a point grasp (a force per hand). Each arm's model
 * quantities (M with armature, the bias h with gravity, the passive forces, the hand's J and
 * J_dot q_dot) come from MuJoCo's C API on the arm's own file, as a controller on a robot
 * would use its model library; the scene and the scenario come from the JSON the host hands
 * over (the scene's arm files resolved to absolute paths). Built against the mujoco Python
 * package's headers and library:
 *
 *   MJ=$(python -c "import mujoco, os; print(os.path.dirname(mujoco.__file__))")
 *   cc -std=c11 -O2 -shared -fPIC -Iinclude -I$MJ/include \
 *      examples/c_controller/spatial_pd_controller.c -o libspatial_pd.so \
 *      -L$MJ -l:libmujoco.so.4.0.1 -Wl,-rpath,$MJ -lm
 *
 * With -DFLIP_FORCE_SIGN it reads the hands' forces with the wrong sign (a planted error).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "dualarm_controller.h"

#define MAXN 16 /* joints per arm */

#include "json_reader.h"

/* ---- small 3-D algebra ----------------------------------------------------------------- */

static void cross(const double a[3], const double b[3], double out[3]) {
    double c[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
    memcpy(out, c, sizeof c);
}

static double dot(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void matvec(const double m[9], const double v[3], double out[3]) {
    double r[3];
    for (int i = 0; i < 3; i++) r[i] = m[3 * i] * v[0] + m[3 * i + 1] * v[1] + m[3 * i + 2] * v[2];
    memcpy(out, r, sizeof r);
}

static void matmul(const double a[9], const double b[9], double out[9]) {
    double r[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) r[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
    memcpy(out, r, sizeof r);
}

static void transpose(const double a[9], double out[9]) {
    double r[9] = {a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]};
    memcpy(out, r, sizeof r);
}

/* Rotation matrix of the unit quaternion (w, x, y, z). */
static void quat_matrix(const double q[4], double r[9]) {
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double m[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                   2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                   2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)};
    memcpy(r, m, sizeof m);
}

/* Rotation matrix of the rotation vector v (Rodrigues). */
static void expmap(const double v[3], double r[9]) {
    double th = sqrt(dot(v, v));
    double k[9] = {0, -v[2], v[1], v[2], 0, -v[0], -v[1], v[0], 0}, kk[9];
    if (th < 1e-12) {
        for (int i = 0; i < 9; i++) r[i] = (i % 4 == 0) + k[i];
        return;
    }
    for (int i = 0; i < 9; i++) k[i] /= th;
    matmul(k, k, kk);
    for (int i = 0; i < 9; i++) r[i] = (i % 4 == 0) + sin(th) * k[i] + (1 - cos(th)) * kk[i];
}

/* Rotation vector of the rotation matrix r. */
static void logmap(const double r[9], double v[3]) {
    double c = (r[0] + r[4] + r[8] - 1.0) / 2.0;
    c = c < -1.0 ? -1.0 : c > 1.0 ? 1.0 : c;
    double th = acos(c);
    v[0] = (r[7] - r[5]) / 2.0;
    v[1] = (r[2] - r[6]) / 2.0;
    v[2] = (r[3] - r[1]) / 2.0;
    if (th >= 1e-9)
        for (int i = 0; i < 3; i++) v[i] *= th / sin(th);
}

/* |p|^2 I - p p^T added, times m, to inertia (the parallel-axis term). */
static void add_shift(double inertia[9], double m, const double p[3]) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) inertia[3 * i + j] += m * ((i == j) * dot(p, p) - p[i] * p[j]);
}

/* Pseudo-inverse of the 6 x 6 matrix a (row-major) by the symmetric eigen-decomposition of
 * a^T a (Jacobi): a^+ = V diag(1 / lambda) V^T a^T over the eigenvalues above the cutoff. */
static void pinv6(const double a[36], double out[36]) {
    double s[36], v[36];
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++) {
            s[6 * i + j] = 0.0;
            for (int k = 0; k < 6; k++) s[6 * i + j] += a[6 * k + i] * a[6 * k + j];
            v[6 * i + j] = i == j;
        }
    for (int sweep = 0; sweep < 100; sweep++) {
        double off = 0.0;
        for (int p = 0; p < 6; p++)
            for (int q = p + 1; q < 6; q++) off += s[6 * p + q] * s[6 * p + q];
        if (off < 1e-30) break;
        for (int p = 0; p < 6; p++)
            for (int q = p + 1; q < 6; q++) {
                if (fabs(s[6 * p + q]) < 1e-300) continue;
                double th = (s[6 * q + q] - s[6 * p + p]) / (2.0 * s[6 * p + q]);
                double t = (th >= 0 ? 1.0 : -1.0) / (fabs(th) + sqrt(th * th + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), sn = t * c;
                for (int k = 0; k < 6; k++) {
                    double skp = s[6 * k + p], skq = s[6 * k + q];
                    s[6 * k + p] = c * skp - sn * skq;
                    s[6 * k + q] = sn * skp + c * skq;
                }
                for (int k = 0; k < 6; k++) {
                    double spk = s[6 * p + k], sqk = s[6 * q + k];
                    s[6 * p + k] = c * spk - sn * sqk;
                    s[6 * q + k] = sn * spk + c * sqk;
                }
                for (int k = 0; k < 6; k++) {
                    double vkp = v[6 * k + p], vkq = v[6 * k + q];
                    v[6 * k + p] = c * vkp - sn * vkq;
                    v[6 * k + q] = sn * vkp + c * vkq;
                }
            }
    }
    double lmax = 0.0;
    for (int i = 0; i < 6; i++) lmax = fmax(lmax, s[7 * i]);
    /* the eigenvalues of a^T a carry round-off of about 1e-16 x lambda_max, so a zero
     * singular value (the grasp's squeeze direction) comes out near that: cut at 1e-12 x
     * lambda_max (singular values below 1e-6 x sigma_max; the grasp's others are O(1)) */
    double cut = 1e-12 * lmax;
    double b[36]; /* V diag(1/lambda) V^T */
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++) {
            b[6 * i + j] = 0.0;
            for (int k = 0; k < 6; k++)
                if (s[7 * k] > cut) b[6 * i + j] += v[6 * i + k] * v[6 * j + k] / s[7 * k];
        }
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++) {
            out[6 * i + j] = 0.0;
            for (int k = 0; k < 6; k++) out[6 * i + j] += b[6 * i + k] * a[6 * j + k];
        }
}

/* ---- the controller --------------------------------------------------------------------- */

typedef struct {
    mjModel *m;
    mjData *d;
    int n, body, site;
    double base_rot[9];
} arm_t;

typedef struct {
    arm_t arm[2];
    double mass, com[3], inertia[9], d[2][3], p0[3], r0[9], g[3];
    double lift[3], turn[3], t0, t1, setpoint, ramp, dt, int_f;
    double *jd; /* scratch: 6 x nv of the larger arm */
} pd_t;

static const double K_P = 100.0, K_D = 20.0; /* object pose PD, 1/s^2 and 1/s */
static const double K_FP = 0.5, K_FI = 5.0;  /* squeeze PI, 1 and 1/s */
static const double K_SQUEEZE = 10.0;        /* damping of the squeeze rate, 1/s */
static const double K_NULL = 10.0;           /* joint damping in the null space, 1/s */

/* Rest-to-rest quintic 0 -> 1 over [t0, t1]: value, rate, acceleration. */
static void quintic(double t, double t0, double t1, double out[3]) {
    if (t1 <= t0) {
        out[0] = t >= t1 ? 1.0 : 0.0;
        out[1] = out[2] = 0.0;
        return;
    }
    double T = t1 - t0, u = (t - t0) / T;
    u = u < 0.0 ? 0.0 : u > 1.0 ? 1.0 : u;
    out[0] = u * u * u * (10 - 15 * u + 6 * u * u);
    out[1] = 30 * u * u * (1 - u) * (1 - u) / T;
    out[2] = 60 * u * (1 - u) * (1 - 2 * u) / (T * T);
}

static void destroy(void *p) {
    pd_t *c = p;
    for (int i = 0; i < 2; i++) {
        if (c->arm[i].d) mj_deleteData(c->arm[i].d);
        if (c->arm[i].m) mj_deleteModel(c->arm[i].m);
    }
    free(c->jd);
    free(c);
}

/* One arm: its file compiled by MuJoCo, its hand (a site or a body), its base rotation and
 * the world's gravity in its base frame. */
static int load_arm(arm_t *arm, const jval *a, unsigned joints, const double g[3], char *err, size_t len) {
    const jval *file = jget(a, "file"), *hand = jget(a, "hand");
    double quat[4], one[4] = {1, 0, 0, 0};
    if (!file || file->kind != J_STR || !hand || hand->kind != J_STR ||
        numbers(jget(a, "base_quat"), quat, 4, one)) {
        snprintf(err, len, "arms[]: file, hand and base_quat needed");
        return -1;
    }
    char why[500] = "";
    arm->m = mj_loadXML(file->str, NULL, why, sizeof why);
    if (!arm->m) {
        snprintf(err, len, "%s: %s", file->str, why);
        return -1;
    }
    if (arm->m->nv != (int)joints || arm->m->nq != (int)joints) {
        snprintf(err, len, "%s: %d joints; this example needs the file to hold the arm alone (%u)",
                 file->str, (int)arm->m->nv, joints);
        return -1;
    }
    arm->d = mj_makeData(arm->m);
    arm->n = (int)joints;
    arm->site = mj_name2id(arm->m, mjOBJ_SITE, hand->str);
    arm->body = arm->site >= 0 ? arm->m->site_bodyid[arm->site] : mj_name2id(arm->m, mjOBJ_BODY, hand->str);
    if (arm->body < 0) {
        snprintf(err, len, "%s: no site or body %s", file->str, hand->str);
        return -1;
    }
    quat_matrix(quat, arm->base_rot);
    double rt[9];
    transpose(arm->base_rot, rt);
    double gl[3];
    matvec(rt, g, gl);
    for (int k = 0; k < 3; k++) arm->m->opt.gravity[k] = gl[k];
    return 0;
}

static int read_setup(pd_t *c, const dualarm_setup *s, const jval *scene, const jval *scen, char *err, size_t len) {
    const jval *obj = jget(scene, "object"), *grasp = jget(scene, "grasp"), *arms = jget(scene, "arms");
    const jval *pad = jget(grasp, "pad"), *hands = jget(grasp, "hands");
    double gdef[3] = {0, 0, -9.81}, qdef[4] = {1, 0, 0, 0}, q0[4], m, pm, pi, box[3];
    if (numbers(jget(scene, "gravity"), c->g, 3, gdef) || number(jget(obj, "mass"), &m) ||
        numbers(jget(obj, "pos"), c->p0, 3, NULL) || numbers(jget(obj, "quat"), q0, 4, qdef) ||
        number(jget(pad, "mass"), &pm) || number(jget(pad, "inertia"), &pi)) {
        snprintf(err, len, "scene: gravity, object.mass, object.pos and grasp.pad needed");
        return -1;
    }
    double inertia[9] = {0};
    if (!numbers(jget(obj, "box"), box, 3, NULL)) {
        inertia[0] = m * (box[1] * box[1] + box[2] * box[2]) / 12;
        inertia[4] = m * (box[0] * box[0] + box[2] * box[2]) / 12;
        inertia[8] = m * (box[0] * box[0] + box[1] * box[1]) / 12;
    } else {
        const jval *in = jget(obj, "inertia");
        for (int i = 0; i < 3; i++)
            if (numbers(jat(in, (size_t)i), inertia + 3 * i, 3, NULL)) {
                snprintf(err, len, "scene: object.box or object.inertia (3 x 3) needed");
                return -1;
            }
    }
    quat_matrix(q0, c->r0);
    /* the object with its pads (they ride on it) as one body: mass, centre of mass, inertia */
    c->mass = m + 2 * pm;
    for (int i = 0; i < 2; i++)
        if (numbers(jget(jat(hands, (size_t)i), "pos"), c->d[i], 3, NULL)) {
            snprintf(err, len, "scene: grasp.hands[%d].pos needed", i);
            return -1;
        }
    for (int k = 0; k < 3; k++) c->com[k] = (pm * c->d[0][k] + pm * c->d[1][k]) / c->mass;
    double mc[3] = {-c->com[0], -c->com[1], -c->com[2]};
    memcpy(c->inertia, inertia, sizeof inertia);
    add_shift(c->inertia, m, mc);
    for (int i = 0; i < 2; i++) {
        double r[3] = {c->d[i][0] - c->com[0], c->d[i][1] - c->com[1], c->d[i][2] - c->com[2]};
        for (int k = 0; k < 3; k++) c->inertia[4 * k] += pi;
        add_shift(c->inertia, pm, r);
    }
    const jval *traj = jget(scen, "trajectory"), *internal = jget(scen, "internal");
    if (numbers(jget(traj, "lift"), c->lift, 3, NULL) || numbers(jget(traj, "turn"), c->turn, 3, NULL) ||
        number(jget(traj, "start"), &c->t0) || number(jget(traj, "end"), &c->t1) ||
        number(jat(jget(internal, "setpoint"), 0), &c->setpoint) || number(jget(internal, "ramp"), &c->ramp)) {
        snprintf(err, len, "scenario: trajectory (lift, turn, start, end) and internal (setpoint, ramp) needed");
        return -1;
    }
    for (int i = 0; i < 2; i++)
        if (load_arm(&c->arm[i], jat(arms, (size_t)i), s->joints[i], c->g, err, len)) return -1;
    c->dt = s->dt;
    int nv = c->arm[0].n > c->arm[1].n ? c->arm[0].n : c->arm[1].n;
    c->jd = calloc((size_t)(6 * nv), sizeof *c->jd);
    if (!c->jd) {
        snprintf(err, len, "out of memory");
        return -1;
    }
    return 0;
}

static void *create(const dualarm_setup *s, char *err, size_t len) {
    if (s->abi != DUALARM_CONTROLLER_ABI || s->dim != 3 || s->arms != 2 || s->grasp != DUALARM_GRASP_POINT ||
        !s->scene_json) {
        snprintf(err, len, "written for a 3-D scene of two arms and a point grasp (ABI 1)");
        return NULL;
    }
    jval scene, scen;
    const char *p = s->scene_json, *q = s->scenario_json;
    int bad = jparse(&p, &scene, 0);
    bad |= jparse(&q, &scen, 0);
    pd_t *c = bad ? NULL : calloc(1, sizeof *c);
    if (bad) snprintf(err, len, "scene_json or scenario_json: not JSON this reader understands");
    if (c && read_setup(c, s, &scene, &scen, err, len)) {
        destroy(c);
        c = NULL;
    }
    jfree(&scene);
    jfree(&scen);
    return c;
}

static int reset(void *p, char *err, size_t len) {
    (void)err, (void)len;
    ((pd_t *)p)->int_f = 0.0;
    return 0;
}

/* One arm's terms at (q, qd), world frame: the hand's position Jacobian j (3 x n), J_dot q_dot
 * (3), M (n x n, with armature), the bias h (with gravity) and the passive forces. */
static void arm_terms(pd_t *c, arm_t *a, const double *q, const double *qd, double *j, double jdq[3],
                      double *mm, double *h, double *pas) {
    const mjModel *m = a->m;
    mjData *d = a->d;
    int n = a->n;
    for (int k = 0; k < n; k++) {
        d->qpos[k] = q[k];
        d->qvel[k] = qd[k];
    }
    mj_kinematics(m, d);
    mj_comPos(m, d);
    mj_makeM(m, d);
    mj_fullM(m, d, mm);
    mj_comVel(m, d);
    mj_rne(m, d, 0, h);
    mj_passive(m, d);
    memcpy(pas, d->qfrc_passive, (size_t)n * sizeof *pas);
    double jl[3 * MAXN];
    const double *point;
    if (a->site >= 0) {
        mj_jacSite(m, d, jl, NULL, a->site);
        point = d->site_xpos + 3 * a->site;
    } else {
        mj_jacBody(m, d, jl, NULL, a->body);
        point = d->xpos + 3 * a->body;
    }
    mj_jacDot(m, d, c->jd, NULL, point, a->body);
    double al[3] = {0, 0, 0};
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < n; k++) al[r] += c->jd[r * n + k] * qd[k];
    matvec(a->base_rot, al, jdq);
    for (int k = 0; k < n; k++) { /* the base's rotation: world columns */
        double col[3] = {jl[k], jl[n + k], jl[2 * n + k]}, w[3];
        matvec(a->base_rot, col, w);
        for (int r = 0; r < 3; r++) j[r * n + k] = w[r];
    }
}

static int step(void *p, double t, const double *x, const double *v, const double *f, double *tau, char *err,
                size_t len) {
    pd_t *c = p;
    (void)err, (void)len;
    const int n1 = c->arm[0].n, n = n1 + c->arm[1].n, off[2] = {0, n1};
    double r[9], rt[9], s[3];
    quat_matrix(x + n + 3, r);
    transpose(r, rt);
    const double *pos = x + n, *vel = v + n, *om = v + n + 3;
    /* the reference pose, twist and acceleration of the object frame */
    quintic(t, c->t0, c->t1, s);
    double p_d[3], v_d[3], a_d[3], w_d[3], al_d[3], st[3], r_d[9], er[9], e_rot[3], acc[3], alpha[3];
    for (int k = 0; k < 3; k++) {
        p_d[k] = c->p0[k] + s[0] * c->lift[k];
        v_d[k] = s[1] * c->lift[k];
        a_d[k] = s[2] * c->lift[k];
        st[k] = s[0] * c->turn[k];
        w_d[k] = s[1] * c->turn[k];
        al_d[k] = s[2] * c->turn[k];
    }
    expmap(st, r_d);
    matmul(r_d, c->r0, r_d);
    matmul(r_d, rt, er);
    logmap(er, e_rot);
    for (int k = 0; k < 3; k++) {
        acc[k] = a_d[k] + K_D * (v_d[k] - vel[k]) + K_P * (p_d[k] - pos[k]);
        alpha[k] = al_d[k] + K_D * (w_d[k] - om[k]) + K_P * e_rot[k];
    }
    /* the wrench the hands must apply about the object frame's origin (Newton-Euler at c) */
    double cw[3], t1[3], t2[3], a_c[3], iw[9], force[3], moment[3], iwo[3];
    matvec(r, c->com, cw);
    cross(alpha, cw, t1);
    cross(om, cw, t2);
    cross(om, t2, t2);
    for (int k = 0; k < 3; k++) a_c[k] = acc[k] + t1[k] + t2[k];
    matmul(r, c->inertia, iw);
    matmul(iw, rt, iw);
    for (int k = 0; k < 3; k++) force[k] = c->mass * (a_c[k] - c->g[k]);
    matvec(iw, alpha, moment);
    matvec(iw, om, iwo);
    cross(om, iwo, t1);
    cross(cw, force, t2);
    for (int k = 0; k < 3; k++) moment[k] += t1[k] + t2[k];
    /* the grasp: W (6 x 6) and the squeeze direction e (hand 1 toward hand 2) */
    double ri[2][3], w[36] = {0}, wp[36], e[3], b[6];
    for (int i = 0; i < 2; i++) matvec(r, c->d[i], ri[i]);
    for (int i = 0; i < 2; i++) {
        for (int k = 0; k < 3; k++) w[6 * k + 3 * i + k] = 1.0;
        const double *q = ri[i];
        double sk[9] = {0, -q[2], q[1], q[2], 0, -q[0], -q[1], q[0], 0};
        for (int a = 0; a < 3; a++)
            for (int bb = 0; bb < 3; bb++) w[6 * (3 + a) + 3 * i + bb] = sk[3 * a + bb];
    }
    pinv6(w, wp);
    for (int k = 0; k < 3; k++) e[k] = ri[1][k] - ri[0][k];
    double en = sqrt(dot(e, e));
    for (int k = 0; k < 3; k++) {
        e[k] /= en;
        b[k] = e[k] / sqrt(2.0);
        b[3 + k] = -e[k] / sqrt(2.0);
    }
    /* the squeeze: measured, PI toward the ramped setpoint (f_1 = c e, f_2 = -c e) */
    double ramp[3];
    quintic(t, 0.0, c->ramp, ramp);
    double v_id = c->setpoint * ramp[0];
#ifdef FLIP_FORCE_SIGN
    double v_i = -(dot(e, f) - dot(e, f + 3)) / 2.0;
#else
    double v_i = (dot(e, f) - dot(e, f + 3)) / 2.0;
#endif
    double ferr = v_id - v_i;
    c->int_f += ferr * c->dt;
    double v_cmd = v_id + K_FP * ferr + K_FI * c->int_f;
    double wrench[6] = {force[0], force[1], force[2], moment[0], moment[1], moment[2]}, fh[6];
    for (int k = 0; k < 6; k++) {
        fh[k] = (k < 3 ? e[k] : -e[k - 3]) * v_cmd;
        for (int l = 0; l < 6; l++) fh[k] += wp[6 * k + l] * wrench[l];
    }
    /* each hand's acceleration as a point of the object, with the squeeze rate damped */
    double j[2][3 * MAXN], jdq[2][3], mm[MAXN * MAXN], h[MAXN], pas[MAXN], pdot[6], bp = 0.0;
    double mms[2][MAXN * MAXN], hs[2][MAXN], pass[2][MAXN];
    for (int i = 0; i < 2; i++) {
        arm_t *a = &c->arm[i];
        arm_terms(c, a, x + off[i], v + off[i], j[i], jdq[i], mm, h, pas);
        memcpy(mms[i], mm, sizeof mm);
        memcpy(hs[i], h, sizeof h);
        memcpy(pass[i], pas, sizeof pas);
        for (int rr = 0; rr < 3; rr++) {
            pdot[3 * i + rr] = 0.0;
            for (int k = 0; k < a->n; k++) pdot[3 * i + rr] += j[i][rr * a->n + k] * v[off[i] + k];
        }
    }
    for (int k = 0; k < 6; k++) bp += b[k] * pdot[k];
    for (int i = 0; i < 2; i++) {
        const arm_t *a = &c->arm[i];
        const int na = a->n;
        const double *qdi = v + off[i], *ji = j[i];
        double acc_h[3], target[3];
        cross(alpha, ri[i], t1);
        cross(om, ri[i], t2);
        cross(om, t2, t2);
        for (int k = 0; k < 3; k++) {
            acc_h[k] = acc[k] + t1[k] + t2[k];
            target[k] = acc_h[k] - K_SQUEEZE * b[3 * i + k] * bp - jdq[i][k];
        }
        /* J^+ = J^T (J J^T)^-1 (3 x 3 inverse by cofactors) */
        double g[9] = {0}, gi[9];
        for (int a1 = 0; a1 < 3; a1++)
            for (int b1 = 0; b1 < 3; b1++)
                for (int k = 0; k < na; k++) g[3 * a1 + b1] += ji[a1 * na + k] * ji[b1 * na + k];
        double det = g[0] * (g[4] * g[8] - g[5] * g[7]) - g[1] * (g[3] * g[8] - g[5] * g[6]) +
                     g[2] * (g[3] * g[7] - g[4] * g[6]);
        for (int a1 = 0; a1 < 3; a1++)
            for (int b1 = 0; b1 < 3; b1++) {
                int r1 = (b1 + 1) % 3, r2 = (b1 + 2) % 3, c1 = (a1 + 1) % 3, c2 = (a1 + 2) % 3;
                gi[3 * a1 + b1] = (g[3 * r1 + c1] * g[3 * r2 + c2] - g[3 * r1 + c2] * g[3 * r2 + c1]) / det;
            }
        double jp[MAXN][3], qdd[MAXN], damp[MAXN], jd3[3] = {0, 0, 0};
        for (int k = 0; k < na; k++)
            for (int b1 = 0; b1 < 3; b1++) {
                jp[k][b1] = 0.0;
                for (int a1 = 0; a1 < 3; a1++) jp[k][b1] += ji[a1 * na + k] * gi[3 * a1 + b1];
            }
        for (int k = 0; k < na; k++) {
            qdd[k] = jp[k][0] * target[0] + jp[k][1] * target[1] + jp[k][2] * target[2];
            damp[k] = K_NULL * qdi[k];
            for (int rr = 0; rr < 3; rr++) jd3[rr] += ji[rr * na + k] * damp[k];
        }
        /* minus (I - J^+ J) K_null q_dot */
        for (int k = 0; k < na; k++) qdd[k] -= damp[k] - (jp[k][0] * jd3[0] + jp[k][1] * jd3[1] + jp[k][2] * jd3[2]);
        for (int k = 0; k < na; k++) {
            double sum = hs[i][k] - pass[i][k];
            for (int rr = 0; rr < 3; rr++) sum += ji[rr * na + k] * fh[3 * i + rr];
            for (int l = 0; l < na; l++) sum += mms[i][k * na + l] * qdd[l];
            tau[off[i] + k] = sum;
        }
    }
    return 0;
}

/* no diagnostics of its own to record: those two entries stay NULL */
static const dualarm_controller_api API = {
    .abi = DUALARM_CONTROLLER_ABI, .create = create, .reset = reset, .step = step, .destroy = destroy};

const dualarm_controller_api *dualarm_controller(void) { return &API; }
