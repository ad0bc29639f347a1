/* The MuJoCo side of the native coupled loop (bindings/src/mujoco_abi.rs mirrors it): the only code that knows
 * the layout of mjModel / mjData, compiled against the C headers shipped inside the installed
 * `mujoco` Python package (bindings/build.rs finds them).
 *
 * No symbol of libmujoco is linked: dm_load() takes the library the `mujoco` package has
 * already loaded into the process (dlopen with RTLD_NOLOAD on that file: never a second copy),
 * resolves the functions used here, and refuses a library whose mj_version() differs from the
 * headers' mjVERSION_HEADER.
 *
 * A MuJoCo error (mju_error) inside a guarded call does not end the process: a thread-local log
 * handler (MuJoCo's _mjPRIVATE_setTlsLogHandler, the mechanism the mujoco Python bindings use)
 * copies the message and longjmps back to the guard; only MuJoCo's own C frames lie between
 * the setjmp and the longjmp. Warnings and other messages go on to the process's global log
 * handler (the harness's Python warning handler included), as they would without the guard.
 */
#include <dlfcn.h>
#include <setjmp.h>
#include <stdio.h>
#include <string.h>

#include <mujoco/mujoco.h>

/* ---------------------------------------------------------------- the library, resolved once */

typedef struct {
  int (*version)(void);
  void (*step)(const mjModel*, mjData*);
  void (*forward)(const mjModel*, mjData*);
  void (*forward_skip)(const mjModel*, mjData*, int, int);
  void (*runge_kutta)(const mjModel*, mjData*, int);
  void (*check_pos)(const mjModel*, mjData*);
  void (*check_vel)(const mjModel*, mjData*);
  void (*check_acc)(const mjModel*, mjData*);
  void (*contact_force)(const mjModel*, const mjData*, int, mjtNum*);
  void (*mul_mat_vec3)(mjtNum*, const mjtNum*, const mjtNum*);
  void (*mul_mat_t_vec3)(mjtNum*, const mjtNum*, const mjtNum*);
  void (*mul_mat_mat)(mjtNum*, const mjtNum*, const mjtNum*, int, int, int);
  void (*kinematics)(const mjModel*, mjData*);
  void (*com_pos)(const mjModel*, mjData*);
  void (*make_m)(const mjModel*, mjData*);
  void (*full_m)(const mjModel*, const mjData*, mjtNum*);
  void (*com_vel)(const mjModel*, mjData*);
  void (*rne)(const mjModel*, mjData*, int, mjtNum*);
  void (*jac_site)(const mjModel*, const mjData*, mjtNum*, mjtNum*, int);
  void (*jac_body)(const mjModel*, const mjData*, mjtNum*, mjtNum*, int);
  void (*jac_dot)(const mjModel*, const mjData*, mjtNum*, mjtNum*, const mjtNum*, int);
  mjfLogHandler (*set_tls_log)(mjfLogHandler);
  mjfLogHandler (*global_log)(void);
  mjfTime* cb_time;
} Api;

static Api api;
static int api_ready = 0;

int dm_header_version(void) { return mjVERSION_HEADER; }

/* Resolve the functions from the already-loaded library at `path`. Returns 0, or 1 (the
 * library is not loaded in this process), 2 (a symbol is missing; named in err), 3 (the
 * library's version differs from the headers'), 4 (a second library after a first was
 * taken). Called with the GIL held (one caller). */
int dm_load(const char* path, char* err, int errlen) {
  void* h = dlopen(path, RTLD_NOW | RTLD_NOLOAD);
  if (!h) {
    snprintf(err, errlen, "%s: not loaded in this process (import mujoco first)", path);
    return 1;
  }
  if (api_ready) {
    /* resolved before: the same library, or a second one, refused */
    int (*version)(void) = NULL;
    *(void**)(&version) = dlsym(h, "mj_version");
    if ((void*)version != (void*)api.version) {
      snprintf(err, errlen, "%s: another MuJoCo library than the one the native loop uses", path);
      return 4;
    }
    return 0;
  }
#define DM_SYM(field, name)                                          \
  do {                                                               \
    *(void**)(&api.field) = dlsym(h, name);                          \
    if (!api.field) {                                                \
      snprintf(err, errlen, "%s: no symbol %s", path, name);         \
      return 2;                                                      \
    }                                                                \
  } while (0)
  DM_SYM(version, "mj_version");
  DM_SYM(step, "mj_step");
  DM_SYM(forward, "mj_forward");
  DM_SYM(forward_skip, "mj_forwardSkip");
  DM_SYM(runge_kutta, "mj_RungeKutta");
  DM_SYM(check_pos, "mj_checkPos");
  DM_SYM(check_vel, "mj_checkVel");
  DM_SYM(check_acc, "mj_checkAcc");
  DM_SYM(contact_force, "mj_contactForce");
  DM_SYM(mul_mat_vec3, "mju_mulMatVec3");
  DM_SYM(mul_mat_t_vec3, "mju_mulMatTVec3");
  DM_SYM(mul_mat_mat, "mju_mulMatMat");
  DM_SYM(kinematics, "mj_kinematics");
  DM_SYM(com_pos, "mj_comPos");
  DM_SYM(make_m, "mj_makeM");
  DM_SYM(full_m, "mj_fullM");
  DM_SYM(com_vel, "mj_comVel");
  DM_SYM(rne, "mj_rne");
  DM_SYM(jac_site, "mj_jacSite");
  DM_SYM(jac_body, "mj_jacBody");
  DM_SYM(jac_dot, "mj_jacDot");
  DM_SYM(set_tls_log, "_mjPRIVATE_setTlsLogHandler");
  DM_SYM(global_log, "_mjPRIVATE_getGlobalLogHandler");
  DM_SYM(cb_time, "mjcb_time");
#undef DM_SYM
  int v = api.version();
  if (v != mjVERSION_HEADER) {
    snprintf(err, errlen, "%s: library version %d, but dualarm was built against headers %d",
             path, v, mjVERSION_HEADER);
    return 3;
  }
  api_ready = 1;
  return 0;
}

/* The version of the loaded library (dm_load must have succeeded). */
int dm_library_version(void) { return api.version(); }

/* The profiling-timer callback mjcb_time (a process global), and a setter. */
void* dm_get_timer(void) { return (void*)*api.cb_time; }
void dm_set_timer(void* f) { *api.cb_time = (mjfTime)f; }

/* ------------------------------------------------------------------------- the error guard */

static _Thread_local jmp_buf dm_jmp;
static _Thread_local char dm_msg[1024];

static void dm_log(const mjLogMessage* msg) {
  if (msg->level >= mjLOG_ERROR) {
    snprintf(dm_msg, sizeof dm_msg, "%s", msg->subject);
    longjmp(dm_jmp, 1);
  }
  mjfLogHandler g = api.global_log();
  if (g) g(msg);
}

/* ------------------------------------------------------------------------------ the plant */

enum { DM_PADS = 0, DM_CONTACT = 1 };
enum { DM_MAXJ = 64, DM_MAXEQ = 64 };
enum { DM_MAXARMS = 8 }; /* the most arms (pads) a plant or a scene holds: the core's MAX_HANDS */

/* What the loop reads and writes, found by the Python plant (names resolved there). */
typedef struct {
  const mjModel* m;
  mjData* d;
  int n;             /* arm joints, every arm */
  int substeps;      /* RK4 steps per period */
  int qadr[DM_MAXJ]; /* n + 3: arm joints then object x, y, theta */
  int vadr[DM_MAXJ];
  int acts[DM_MAXJ]; /* n */
  int variant;       /* DM_PADS, DM_CONTACT */
  int pad_q[DM_MAXARMS], sens_adr[DM_MAXARMS], sens_site[DM_MAXARMS];
  int neq, eq_rows[DM_MAXEQ];
  int finger[DM_MAXARMS];
  int rigid;                  /* pads of a rigid grasp: f = [f1x, f1y, n1, f2x, f2y, n2, ...] */
  int torque_adr[DM_MAXARMS]; /* rigid: the pads' torque sensors */
  int arms;                   /* contacts (pads or fingers), 2..DM_MAXARMS */
} DmPlant;

/* Sizes the Rust side checks before filling a DmPlant. */
int dm_max_joints(void) { return DM_MAXJ; }
int dm_max_eq_rows(void) { return DM_MAXEQ; }
int dm_nu(const mjModel* m) { return m->nu; }
int dm_nq(const mjModel* m) { return m->nq; }
int dm_nv(const mjModel* m) { return m->nv; }
int dm_nsensordata(const mjModel* m) { return m->nsensordata; }
int dm_nsite(const mjModel* m) { return m->nsite; }
int dm_ngeom(const mjModel* m) { return m->ngeom; }
int dm_nbody(const mjModel* m) { return m->nbody; }

/* The measurement at the current state: x = [q, phi], v, the force on the object at each
 * contact f = [f1x, f1y, f2x, f2y, ...] (world, N), the penetrations delta (m), the largest connect
 * violation (m) and the time (s). Exactly what the Python plant reads. */
void dm_read(const DmPlant* p, double* x, double* v, double* f, double* delta, double* resid,
             double* t) {
  const mjModel* m = p->m;
  const mjData* d = p->d;
  for (int i = 0; i < p->n + 3; i++) {
    x[i] = d->qpos[p->qadr[i]];
    v[i] = d->qvel[p->vadr[i]];
  }
  *t = d->time;
  if (p->variant == DM_PADS) {
    int w = p->rigid ? 3 : 2;
    for (int i = 0; i < p->arms; i++) {
      mjtNum fw[3];
      const mjtNum* xm = d->site_xmat + 9 * p->sens_site[i];
      api.mul_mat_vec3(fw, xm, d->sensordata + p->sens_adr[i]);
      f[w * i] = -fw[0];
      f[w * i + 1] = -fw[1];
      if (p->rigid) {
        mjtNum tw[3];
        api.mul_mat_vec3(tw, xm, d->sensordata + p->torque_adr[i]);
        f[w * i + 2] = -tw[2];
      }
      delta[i] = d->qpos[p->pad_q[i]];
    }
    double r = 0.0;
    for (int k = 0; k < p->neq; k++) {
      double a = d->efc_pos[p->eq_rows[k]];
      a = a < 0 ? -a : a;
      if (a != a) { r = a; break; } /* NaN propagates, as numpy's max does */
      if (a > r) r = a;
    }
    *resid = r;
  } else {
    for (int i = 0; i < p->arms; i++) f[2 * i] = f[2 * i + 1] = delta[i] = 0.0;
    for (int j = 0; j < d->ncon; j++) {
      const mjContact* con = d->contact + j;
      for (int i = 0; i < p->arms; i++) {
        int g = p->finger[i];
        if (con->geom[0] != g && con->geom[1] != g) continue;
        mjtNum f6[6], fw[3];
        api.contact_force(m, d, j, f6);
        api.mul_mat_t_vec3(fw, con->frame, f6);
        if (con->geom[1] == g) {
          fw[0] = -fw[0];
          fw[1] = -fw[1];
        }
        f[2 * i] += fw[0];
        f[2 * i + 1] += fw[1];
        double pen = -con->dist;
        if (pen > delta[i]) delta[i] = pen;
      }
    }
    *resid = 0.0;
  }
}

/* The state alone: x = [q, phi], v (the open-loop replay). */
void dm_state(const DmPlant* p, double* x, double* v) {
  for (int i = 0; i < p->n + 3; i++) {
    x[i] = p->d->qpos[p->qadr[i]];
    v[i] = p->d->qvel[p->vadr[i]];
  }
}

/* First warning whose counter rose above before[]; -1 for none. */
static int dm_new_warning(const mjData* d, const int* before) {
  for (int i = 0; i < mjNWARNING; i++)
    if (d->warning[i].number > before[i]) return i;
  return -1;
}

/* One guarded MuJoCo stage: 0 = first substep of a period (split mj_step), 1 = mj_step,
 * 2 = mj_forward. Returns 0, or 1 after a MuJoCo error (message in dm_msg). */
static int dm_guarded_md(const mjModel* m, mjData* d, int what);

static int dm_guarded(const DmPlant* p, int what) { return dm_guarded_md(p->m, p->d, what); }

static int dm_guarded_md(const mjModel* m, mjData* d, int what) {
  mjfLogHandler prev = api.set_tls_log(dm_log);
  if (setjmp(dm_jmp) != 0) {
    api.set_tls_log(prev);
    return 1;
  }
  if (what == 0) {
    /* mj_step with its forward pass split: positions and velocities are those the sensors
     * were just evaluated at (the period's closing mj_forward), so only the acceleration
     * stage is recomputed for the new controls, without the sensors (the RK4 stages skip
     * them too, and the period's closing mj_forward evaluates them again before anything
     * reads them). The state and the sensors read are bit for bit mj_step's (mj_step =
     * checkPos, checkVel, forward, checkAcc, RungeKutta(4) under RK4; tested). */
    api.check_pos(m, d);
    api.check_vel(m, d);
    api.forward_skip(m, d, mjSTAGE_VEL, 1);
    api.check_acc(m, d);
    api.runge_kutta(m, d, 4);
  } else if (what == 1) {
    api.step(m, d);
  } else {
    api.forward(m, d);
  }
  api.set_tls_log(prev);
  return 0;
}

/* Whether the split first substep is valid for this model: RK4 and no forward/inverse
 * comparison (mj_step then does exactly the split's calls). */
int dm_can_split(const mjModel* m) {
  return m->opt.integrator == mjINT_RK4 && !(m->opt.enableflags & mjENBL_FWDINV);
}

/* Hold tau (n, N m) on the motors over one period: `substeps` RK4 steps (the first split when
 * `split`), then mj_forward (the sensors at the new state with the held torque). Returns 0;
 * 1 when a MuJoCo warning appeared (its index, the time before the call and its lastinfo in
 * *warn, *t_before, *info; the loop stops there); 2 after a MuJoCo error (message: dm_error). */
int dm_period(const DmPlant* p, const double* tau, int split, int* warn, double* t_before,
              int* info) {
  mjData* d = p->d;
  int before[mjNWARNING];
  for (int i = 0; i < p->n; i++) d->ctrl[p->acts[i]] = tau[i];
  for (int s = 0; s <= p->substeps; s++) {
    int what = s == p->substeps ? 2 : (s == 0 && split ? 0 : 1);
    for (int i = 0; i < mjNWARNING; i++) before[i] = d->warning[i].number;
    *t_before = d->time;
    if (dm_guarded(p, what)) return 2;
    int w = dm_new_warning(d, before);
    if (w >= 0) {
      *warn = w;
      *info = d->warning[w].lastinfo;
      return 1;
    }
  }
  return 0;
}

/* The message of the last MuJoCo error on this thread. */
const char* dm_error(void) { return dm_msg; }

/* mj_step alone, `steps` times, ctrl held (the bench's C bare loop). Returns 0, or 2 after a
 * MuJoCo error. */
int dm_bare(const DmPlant* p, long steps) {
  for (long k = 0; k < steps; k++)
    if (dm_guarded(p, 1)) return 2;
  return 0;
}

/* The bench's MuJoCo side for one arm (dualarm.tools.bench, arm figures): `count` passes over the
 * `nstates` states (rows of q and qd, n each, at the arm's qpos / dof addresses; every other
 * coordinate as the caller left it), each computing with MuJoCo's own functions what the Rust
 * core's SpatialArm::terms computes: mj_kinematics, mj_comPos, mj_makeM then mj_fullM (M),
 * mj_comVel then mj_rne without acceleration (h, gravity included), mj_jacSite (site >= 0) or
 * mj_jacBody (J at the hand), mj_jacDot at the hand point times qd (J_dot q_dot). The last
 * state's results stay in the outputs (M nv x nv, h nv, jac 6 x nv: jacp over jacr, jdq 6), for
 * the check that both sides computed the same thing; jd is scratch (6 x nv). Returns 0, or 1
 * after a MuJoCo error (message: dm_error). */
int dm_arm_terms(const mjModel* m, mjData* d, int n, const int* qadr, const int* vadr,
                 int site, int body, const double* q, const double* qd, int nstates, long count,
                 double* M, double* h, double* jac, double* jd, double* jdq) {
  mjfLogHandler prev = api.set_tls_log(dm_log);
  if (setjmp(dm_jmp) != 0) {
    api.set_tls_log(prev);
    return 1;
  }
  int nv = m->nv;
  for (long c = 0; c < count; c++) {
    for (int s = 0; s < nstates; s++) {
      for (int i = 0; i < n; i++) {
        d->qpos[qadr[i]] = q[s * n + i];
        d->qvel[vadr[i]] = qd[s * n + i];
      }
      api.kinematics(m, d);
      api.com_pos(m, d);
      api.make_m(m, d);
      api.full_m(m, d, M);
      api.com_vel(m, d);
      api.rne(m, d, 0, h);
      const mjtNum* point;
      if (site >= 0) {
        api.jac_site(m, d, jac, jac + 3 * nv, site);
        point = d->site_xpos + 3 * site;
      } else {
        api.jac_body(m, d, jac, jac + 3 * nv, body);
        point = d->xpos + 3 * body;
      }
      api.jac_dot(m, d, jd, jd + 3 * nv, point, body);
      for (int r = 0; r < 6; r++) {
        double a = 0.0;
        for (int i = 0; i < n; i++) a += jd[r * nv + vadr[i]] * qd[s * n + i];
        jdq[r] = a;
      }
    }
  }
  api.set_tls_log(prev);
  return 0;
}

/* --------------------------------------------------------- the 3-D scene (bindings/src/mujoco_spatial.rs)
 * Two to DM_MAXARMS arms, the free object and the sprung pads of
 * dualarm.spatial.scene3d.mujoco_model, read and driven exactly as the Python loop of
 * dualarm.spatial.scene_control does. */

/* The most arms a DmScene holds (the Rust side checks a layout against it). */
int dm_max_arms(void) { return DM_MAXARMS; }

typedef struct {
  const mjModel* m;
  mjData* d;
  int n;                 /* arm joints, every arm's stacked */
  int substeps;
  int qadr[DM_MAXJ];
  int vadr[DM_MAXJ];
  int free_q, free_v, obj;
  int rigid;
  int arms;              /* pads (one per arm), 2..DM_MAXARMS */
  int pad[DM_MAXARMS];   /* the pad bodies; their parents are the hands' bodies */
  double hoff[DM_MAXARMS][9]; /* each hand's frame in its body's frame (the pad's rest rotation) */
  int slide[DM_MAXARMS][3];   /* dof addresses of the pad slides */
  int ball[DM_MAXARMS];       /* first dof address of the pad ball */
} DmScene;

/* The measurement at the current state (after mj_forward): joints, the object frame's pose
 * and twist (its free joint's angular velocity turned from the body frame into the world),
 * each hand's wrench on the object from the pad joints' passive forces (slides along the
 * hand's axes, ball in the pad's frame), time. */
void dm_scene_read(const DmScene* s, double* q, double* qd, double* pos, double* quat,
                   double* twist, double* wrench, double* t) {
  const mjModel* m = s->m;
  const mjData* d = s->d;
  for (int i = 0; i < s->n; i++) {
    q[i] = d->qpos[s->qadr[i]];
    qd[i] = d->qvel[s->vadr[i]];
  }
  for (int k = 0; k < 3; k++) pos[k] = d->qpos[s->free_q + k];
  for (int k = 0; k < 4; k++) quat[k] = d->qpos[s->free_q + 3 + k];
  for (int k = 0; k < 3; k++) twist[k] = d->qvel[s->free_v + k];
  api.mul_mat_vec3(twist + 3, d->xmat + 9 * s->obj, d->qvel + s->free_v + 3);
  int w = 0;
  for (int i = 0; i < s->arms; i++) {
    const double* rb = d->xmat + 9 * m->body_parentid[s->pad[i]];
    double rh[9];
    api.mul_mat_mat(rh, rb, s->hoff[i], 3, 3, 3);
    double ts[3];
    for (int k = 0; k < 3; k++) ts[k] = d->qfrc_passive[s->slide[i][k]];
    api.mul_mat_vec3(wrench + w, rh, ts);
    w += 3;
    if (s->rigid) {
      api.mul_mat_vec3(wrench + w, d->xmat + 9 * s->pad[i], d->qfrc_passive + s->ball[i]);
      w += 3;
    }
  }
  *t = d->time;
}

/* Hold tau (n) in qfrc_applied over one period: `substeps` RK4 steps (the first split as in
 * dm_period: the state is the one the closing mj_forward evaluated), then mj_forward. Returns
 * 0; 1 when a MuJoCo warning appeared (as dm_period); 2 after a MuJoCo error (message:
 * dm_error). */
int dm_scene_period(const DmScene* s, const double* tau, int* warn, double* t_before,
                    int* info) {
  mjData* d = s->d;
  int before[mjNWARNING];
  int split = dm_can_split(s->m);
  for (int i = 0; i < s->n; i++) d->qfrc_applied[s->vadr[i]] = tau[i];
  for (int k = 0; k <= s->substeps; k++) {
    int what = k == s->substeps ? 2 : (k == 0 && split ? 0 : 1);
    for (int i = 0; i < mjNWARNING; i++) before[i] = d->warning[i].number;
    *t_before = d->time;
    if (dm_guarded_md(s->m, d, what)) return 2;
    int w = dm_new_warning(d, before);
    if (w >= 0) {
      *warn = w;
      *info = d->warning[w].lastinfo;
      return 1;
    }
  }
  return 0;
}

/* mj_forward, guarded (the loop's first evaluation). Returns 0, or 2 after a MuJoCo error. */
int dm_scene_forward(const DmScene* s) { return dm_guarded_md(s->m, s->d, 2) ? 2 : 0; }
