/*
 * pd_controller.c: examples/pd_controller.py's PDInternalForce in C11, as a compiled
 * controller library (the C ABI of include/dualarm_controller.h).
 *
 * Computed-torque PD on the object pose with a PI loop on the internal (squeeze) force and
 * damping of the squeeze rate, for the point grasp of a planar scenario; the arms' dynamics
 * (M q_dd + h, eq. 1) compensated and joint damping in each arm's null space. The model comes
 * from the scenario the host hands over (JSON, its model inline): each arm's base, lengths,
 * masses and link inertias (uniform bars unless given), the object's mass, inertia (a uniform
 * box of its size unless given) and half length, the pads' mass, the trajectory and V_Id.
 * Nothing here calls dualarm: this is what a controller written for a robot looks like.
 *
 *   cc -std=c11 -O2 -shared -fPIC -Iinclude examples/c_controller/pd_controller.c \
 *      -o libpd_controller.so -lm
 *   dualarm validate --scenario models/paper_rac.json --variant pads \
 *      --controller ./libpd_controller.so
 *
 * Built with -DFLIP_FORCE_SIGN it reads the contact forces with the wrong sign (a planted
 * error the gate must catch: tests/test_compiled.py).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dualarm_controller.h"

#define MAXN 16 /* links per arm */
#define PI 3.14159265358979323846

#include "json_reader.h"

/* ---- the controller ---- */

typedef struct {
    int n;
    double base[2], base_angle, l[MAXN], m[MAXN], inertia[MAXN];
} arm_t;

typedef struct {
    arm_t arm[2];
    double mass, inertia, a, pad;
    double start[3], goal[3], t0, duration;
    double v_id, dt, int_f, v_i;
} pd_t;

static const double K_P = 140.0, K_D = 70.0; /* object pose PD, 1/s^2 and 1/s */
static const double K_FP = 0.5, K_FI = 30.0; /* internal force PI, 1 and 1/s */
static const double K_SQUEEZE = 90.0;        /* damping of the squeeze rate, 1/s */
static const double K_NULL = 20.0;           /* joint damping in the null space, 1/s */

/* Read the model and the scenario's values; the reason into err when one is missing. */
static int read_setup(pd_t *c, const jval *s, const dualarm_setup *setup, char *err, size_t len) {
    const jval *model = jget(s, "model"), *arms = jget(model, "arms");
    const jval *obj = jget(model, "object"), *traj = jget(s, "trajectory");
    if (!arms || arms->kind != J_ARR || arms->len != 2) {
        snprintf(err, len, "model.arms: expected two arms");
        return -1;
    }
    for (int i = 0; i < 2; i++) {
        const jval *a = &arms->items[i];
        arm_t *arm = &c->arm[i];
        arm->n = (int)setup->joints[i];
        if (arm->n < 1 || arm->n > MAXN) {
            snprintf(err, len, "arm %d: %d links (1 to %d supported)", i + 1, arm->n, MAXN);
            return -1;
        }
        if (numbers(jget(a, "base"), arm->base, 2, NULL) || number(jget(a, "base_angle"), &arm->base_angle) ||
            numbers(jget(a, "lengths"), arm->l, (size_t)arm->n, NULL) ||
            numbers(jget(a, "masses"), arm->m, (size_t)arm->n, NULL)) {
            snprintf(err, len, "model.arms[%d]: base, base_angle, lengths and masses needed", i);
            return -1;
        }
        const jval *in = jget(a, "inertias");
        for (int k = 0; k < arm->n; k++) {
            const jval *x = in && in->kind == J_ARR && (size_t)k < in->len ? &in->items[k] : NULL;
            arm->inertia[k] = x && x->kind == J_NUM ? x->num : arm->m[k] * arm->l[k] * arm->l[k] / 12.0;
        }
    }
    double size[2];
    if (number(jget(obj, "mass"), &c->mass) || number(jget(obj, "half_length"), &c->a)) {
        snprintf(err, len, "model.object: mass and half_length needed");
        return -1;
    }
    if (number(jget(obj, "inertia"), &c->inertia)) {
        if (numbers(jget(obj, "size"), size, 2, NULL)) {
            snprintf(err, len, "model.object: inertia or size needed");
            return -1;
        }
        c->inertia = c->mass * (size[0] * size[0] + size[1] * size[1]) / 12.0;
    }
    if (number(jget(jget(model, "contact"), "pad_mass"), &c->pad)) c->pad = 0.0;
    double vid[1];
    if (numbers(jget(jget(model, "grasp"), "object_pose"), c->start, 3, NULL) ||
        numbers(jget(traj, "goal"), c->goal, 3, NULL) || number(jget(traj, "start"), &c->t0) ||
        number(jget(traj, "duration"), &c->duration) ||
        numbers(jget(jget(s, "force"), "V_Id"), vid, 1, NULL)) {
        snprintf(err, len, "grasp.object_pose, trajectory (goal, start, duration) and force.V_Id needed");
        return -1;
    }
    c->v_id = vid[0];
    c->dt = setup->dt;
    return 0;
}

static void *create(const dualarm_setup *setup, char *err, size_t len) {
    if (setup->abi != DUALARM_CONTROLLER_ABI || setup->dim != 2 || setup->arms != 2 ||
        setup->grasp != DUALARM_GRASP_POINT) {
        snprintf(err, len, "written for a planar point grasp of two arms (ABI 1)");
        return NULL;
    }
    const char *p = setup->scenario_json;
    jval doc;
    if (jparse(&p, &doc, 0)) {
        jfree(&doc);
        snprintf(err, len, "scenario_json: not JSON this reader understands");
        return NULL;
    }
    pd_t *c = calloc(1, sizeof *c);
    if (!c || read_setup(c, &doc, setup, err, len)) {
        if (!c) snprintf(err, len, "out of memory");
        free(c);
        c = NULL;
    }
    jfree(&doc);
    return c;
}

static int reset(void *ctl, char *err, size_t len) {
    (void)err, (void)len;
    ((pd_t *)ctl)->int_f = 0.0;
    return 0;
}

/* The chain at q: joint positions p[k] (p[n] the tip), link COMs c[k], world angles e[k]. */
typedef struct {
    double p[MAXN + 1][2], c[MAXN][2], e[MAXN][2];
} chain_t;

static void chain(const arm_t *a, const double *q, chain_t *ch) {
    double th = a->base_angle, x = a->base[0], y = a->base[1];
    for (int k = 0; k < a->n; k++) {
        th += q[k];
        ch->e[k][0] = cos(th);
        ch->e[k][1] = sin(th);
        ch->p[k][0] = x;
        ch->p[k][1] = y;
        ch->c[k][0] = x + 0.5 * a->l[k] * ch->e[k][0];
        ch->c[k][1] = y + 0.5 * a->l[k] * ch->e[k][1];
        x += a->l[k] * ch->e[k][0];
        y += a->l[k] * ch->e[k][1];
    }
    ch->p[a->n][0] = x;
    ch->p[a->n][1] = y;
}

/* Tip Jacobian (2 x n, row-major in j[2][MAXN]). */
static void jacobian(const arm_t *a, const chain_t *ch, double j[2][MAXN]) {
    for (int k = 0; k < a->n; k++) {
        j[0][k] = -(ch->p[a->n][1] - ch->p[k][1]);
        j[1][k] = ch->p[a->n][0] - ch->p[k][0];
    }
}

/* J_dot q_dot of the tip (2). */
static void jdot_qdot(const arm_t *a, const chain_t *ch, const double *qd, double out[2]) {
    double w = 0.0;
    out[0] = out[1] = 0.0;
    for (int k = 0; k < a->n; k++) {
        w += qd[k];
        out[0] -= a->l[k] * w * w * ch->e[k][0];
        out[1] -= a->l[k] * w * w * ch->e[k][1];
    }
}

/* M(q) with the pad as a point mass at the tip (eq. 1). */
static void mass_matrix(const arm_t *a, const chain_t *ch, double pad, double m[MAXN][MAXN]) {
    const double *t = ch->p[a->n];
    for (int i = 0; i < a->n; i++)
        for (int j = i; j < a->n; j++) {
            double s = 0.0;
            for (int k = j; k < a->n; k++) {
                double di[2] = {ch->c[k][0] - ch->p[i][0], ch->c[k][1] - ch->p[i][1]};
                double dj[2] = {ch->c[k][0] - ch->p[j][0], ch->c[k][1] - ch->p[j][1]};
                s += a->m[k] * (di[0] * dj[0] + di[1] * dj[1]) + a->inertia[k];
            }
            double ti[2] = {t[0] - ch->p[i][0], t[1] - ch->p[i][1]};
            double tj[2] = {t[0] - ch->p[j][0], t[1] - ch->p[j][1]};
            s += pad * (ti[0] * tj[0] + ti[1] * tj[1]);
            m[i][j] = m[j][i] = s;
        }
}

/* Coriolis and centrifugal torques h(q, q_dot) (no gravity: the horizontal plane). */
static void bias(const arm_t *a, const chain_t *ch, const double *qd, double pad, double *h) {
    double acom[MAXN][2], acc[2] = {0.0, 0.0}, w = 0.0;
    for (int k = 0; k < a->n; k++) {
        w += qd[k];
        double w2 = w * w;
        acom[k][0] = acc[0] - 0.5 * a->l[k] * w2 * ch->e[k][0];
        acom[k][1] = acc[1] - 0.5 * a->l[k] * w2 * ch->e[k][1];
        acc[0] -= a->l[k] * w2 * ch->e[k][0];
        acc[1] -= a->l[k] * w2 * ch->e[k][1];
    }
    for (int i = 0; i < a->n; i++) {
        double s = 0.0;
        for (int k = i; k < a->n; k++) {
            double d[2] = {ch->c[k][0] - ch->p[i][0], ch->c[k][1] - ch->p[i][1]};
            s += a->m[k] * (-d[1] * acom[k][0] + d[0] * acom[k][1]);
        }
        double d[2] = {ch->p[a->n][0] - ch->p[i][0], ch->p[a->n][1] - ch->p[i][1]};
        s += pad * (-d[1] * acc[0] + d[0] * acc[1]);
        h[i] = s;
    }
}

/* Right pseudo-inverse of the 2 x n Jacobian, J^T (J J^T)^-1 (n x 2). */
static void pinv2(int n, double j[2][MAXN], double jp[MAXN][2]) {
    double g00 = 0, g01 = 0, g11 = 0;
    for (int k = 0; k < n; k++) {
        g00 += j[0][k] * j[0][k];
        g01 += j[0][k] * j[1][k];
        g11 += j[1][k] * j[1][k];
    }
    double det = g00 * g11 - g01 * g01;
    for (int k = 0; k < n; k++) {
        jp[k][0] = (j[0][k] * g11 - j[1][k] * g01) / det;
        jp[k][1] = (j[1][k] * g00 - j[0][k] * g01) / det;
    }
}

/* The object's quintic rest-to-rest motion: pose, velocity, acceleration at t. */
static void reference(const pd_t *c, double t, double pose[3], double vel[3], double acc[3]) {
    double tau = (t - c->t0) / c->duration;
    tau = tau < 0.0 ? 0.0 : tau > 1.0 ? 1.0 : tau;
    int inside = t > c->t0 && t < c->t0 + c->duration;
    double s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
    double sd = inside ? 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / c->duration : 0.0;
    double sdd = inside ? 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (c->duration * c->duration) : 0.0;
    for (int k = 0; k < 3; k++) {
        double d = c->goal[k] - c->start[k];
        pose[k] = c->start[k] + d * s;
        vel[k] = d * sd;
        acc[k] = d * sdd;
    }
}

static int step(void *ctl, double t, const double *x, const double *v, const double *f,
                double *tau, char *err, size_t len) {
    pd_t *c = ctl;
    (void)err, (void)len;
    const int n1 = c->arm[0].n, n = n1 + c->arm[1].n, off[2] = {0, n1};
    const double *phi = x + n, *phid = v + n, th = phi[2];
    const double cs = cos(th), sn = sin(th);
    chain_t ch[2];
    double j[2][2][MAXN], pdot[4];
    for (int i = 0; i < 2; i++) {
        chain(&c->arm[i], x + off[i], &ch[i]);
        jacobian(&c->arm[i], &ch[i], j[i]);
        for (int r = 0; r < 2; r++) {
            pdot[2 * i + r] = 0.0;
            for (int k = 0; k < c->arm[i].n; k++) pdot[2 * i + r] += j[i][r][k] * v[off[i] + k];
        }
    }
    /* the grasp (eqs. 3-5): contact offsets r_i, W^+ = W^T (W W^T)^-1, B = [c, s, -c, -s] */
    const double r[2][2] = {{-c->a * cs, -c->a * sn}, {c->a * cs, c->a * sn}};
    double w[3][4] = {{1, 0, 1, 0}, {0, 1, 0, 1}, {-r[0][1], r[0][0], -r[1][1], r[1][0]}};
    double g[3][3], gi[3][3], wp[4][3];
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            g[a][b] = 0.0;
            for (int k = 0; k < 4; k++) g[a][b] += w[a][k] * w[b][k];
        }
    double det = g[0][0] * (g[1][1] * g[2][2] - g[1][2] * g[2][1]) -
                 g[0][1] * (g[1][0] * g[2][2] - g[1][2] * g[2][0]) +
                 g[0][2] * (g[1][0] * g[2][1] - g[1][1] * g[2][0]);
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            int a1 = (b + 1) % 3, a2 = (b + 2) % 3, b1 = (a + 1) % 3, b2 = (a + 2) % 3;
            gi[a][b] = (g[a1][b1] * g[a2][b2] - g[a1][b2] * g[a2][b1]) / det;
        }
    for (int k = 0; k < 4; k++)
        for (int b = 0; b < 3; b++) {
            wp[k][b] = 0.0;
            for (int a = 0; a < 3; a++) wp[k][b] += w[a][k] * gi[a][b];
        }
    const double bvec[4] = {cs, sn, -cs, -sn};
    /* the object's rate as the tips see it, (W^+)^T p_dot */
    double phid_tips[3], pose_d[3], vel_d[3], acc_d[3], e[3], acc[3];
    for (int b = 0; b < 3; b++) {
        phid_tips[b] = 0.0;
        for (int k = 0; k < 4; k++) phid_tips[b] += wp[k][b] * pdot[k];
    }
    reference(c, t, pose_d, vel_d, acc_d);
    for (int k = 0; k < 3; k++) e[k] = pose_d[k] - phi[k];
    e[2] = fmod(fmod(e[2] + PI, 2.0 * PI) + 2.0 * PI, 2.0 * PI) - PI;
    for (int k = 0; k < 3; k++) acc[k] = acc_d[k] + K_D * (vel_d[k] - phid_tips[k]) + K_P * e[k];
    /* the squeeze: V_I = (B^T B)^-1 B^T F, PI toward V_Id */
    double bf = 0.0, bp = 0.0;
    for (int k = 0; k < 4; k++) {
#ifdef FLIP_FORCE_SIGN
        bf -= bvec[k] * f[k];
#else
        bf += bvec[k] * f[k];
#endif
        bp += bvec[k] * pdot[k];
    }
    const double v_i = bf / 2.0, ferr = c->v_id - v_i;
    c->v_i = v_i;
    c->int_f += ferr * c->dt;
    const double v_cmd = c->v_id + K_FP * ferr + K_FI * c->int_f;
    const double wrench[3] = {c->mass * acc[0], c->mass * acc[1], c->inertia * acc[2]};
    double f_obj[4], pdd[4];
    for (int k = 0; k < 4; k++) {
        f_obj[k] = bvec[k] * v_cmd;
        for (int b = 0; b < 3; b++) f_obj[k] += wp[k][b] * wrench[b];
    }
    /* the contacts' accelerations J_o acc + J_o_dot phi_dot (eq. 10), the squeeze rate damped */
    for (int i = 0; i < 2; i++) {
        pdd[2 * i] = acc[0] - r[i][1] * acc[2] - phid[2] * r[i][0] * phid[2];
        pdd[2 * i + 1] = acc[1] + r[i][0] * acc[2] - phid[2] * r[i][1] * phid[2];
    }
    for (int k = 0; k < 4; k++) pdd[k] -= K_SQUEEZE * bvec[k] * (bp / 2.0);
    for (int i = 0; i < 2; i++) {
        const arm_t *a = &c->arm[i];
        const double *qdi = v + off[i];
        double jp[MAXN][2], jdq[2], m[MAXN][MAXN], h[MAXN], qdd[MAXN], damp[MAXN];
        pinv2(a->n, j[i], jp);
        jdot_qdot(a, &ch[i], qdi, jdq);
        const double rhs[2] = {pdd[2 * i] - jdq[0], pdd[2 * i + 1] - jdq[1]};
        for (int k = 0; k < a->n; k++) {
            qdd[k] = jp[k][0] * rhs[0] + jp[k][1] * rhs[1];
            damp[k] = K_NULL * qdi[k];
        }
        /* minus (I - J^+ J) K_null q_dot */
        double jd[2] = {0.0, 0.0};
        for (int k = 0; k < a->n; k++) {
            jd[0] += j[i][0][k] * damp[k];
            jd[1] += j[i][1][k] * damp[k];
        }
        for (int k = 0; k < a->n; k++) qdd[k] -= damp[k] - (jp[k][0] * jd[0] + jp[k][1] * jd[1]);
        mass_matrix(a, &ch[i], c->pad, m);
        bias(a, &ch[i], qdi, c->pad, h);
        for (int k = 0; k < a->n; k++) {
            double s = h[k] + j[i][0][k] * f_obj[2 * i] + j[i][1][k] * f_obj[2 * i + 1];
            for (int l = 0; l < a->n; l++) s += m[k][l] * qdd[l];
            tau[off[i] + k] = s;
        }
    }
    return 0;
}

static void destroy(void *ctl) { free(ctl); }

/* What it records beside the core's diagnostics: its own squeeze estimate (N; the core's
 * observer computes the same V_I) and its PI integral (N s). */
static int diagnostics(void *ctl, const char **names, uint32_t max, uint32_t *count, char *err,
                       size_t len) {
    (void)ctl;
    if (max < 2) {
        snprintf(err, len, "needs 2 diagnostics");
        return 1;
    }
    names[0] = "v_i";
    names[1] = "int_f";
    *count = 2;
    return 0;
}

static int record(void *ctl, double *values, char *err, size_t len) {
    const pd_t *c = ctl;
    (void)err, (void)len;
    values[0] = c->v_i;
    values[1] = c->int_f;
    return 0;
}

static const dualarm_controller_api API = {DUALARM_CONTROLLER_ABI, 0, create, reset, step, destroy,
                                           diagnostics, record};

const dualarm_controller_api *dualarm_controller(void) { return &API; }
