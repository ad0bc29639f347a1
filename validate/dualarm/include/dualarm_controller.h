/*
 * dualarm_controller.h: the C ABI of a compiled dualarm controller, version 1.
 *
 * A controller library (C, C++, Rust, anything that exports C symbols) is one shared library
 * that exports one function, `dualarm_controller`, returning a table of the controller's
 * functions and the ABI version it was built for. `dualarm validate | simulate | sweep | view
 * --controller path/libname.so` runs it as it runs the built-in controllers, in the plane and
 * in 3-D: it is handed the measurement of every control period and returns the joint torques;
 * the core's observer records the diagnostics, so every level of the gate applies. By default
 * the library runs in a host process of its own (a crash, an abort, exit(), a hang or NaN
 * torques end the run as one failed check naming the library); `--in-process` runs a trusted
 * library on the native loop. docs/compiled_controllers.md is the manual.
 *
 * The vectors are those of the Python protocol, world frame, SI units:
 *   x   = [q_1, q_2, pose]     joint angles (rad), then the object pose:
 *                               planar (x, y, theta) in m and rad;
 *                               3-D (p, quat): origin of the object frame (m) and its
 *                               attitude as a unit quaternion w, x, y, z
 *   v   = [qd_1, qd_2, twist]  joint rates (rad/s), then planar (xd, yd, thetad),
 *                               3-D (v, omega): the origin's velocity (m/s) and the object's
 *                               angular velocity (rad/s)
 *   f   = each hand's force on the object, stacked: planar point grasp (fx, fy) per hand,
 *         rigid (fx, fy, n) (N, N m); 3-D point grasp (fx, fy, fz), rigid (f, n) about the
 *         pad origin (N, N m); measured with the previous period's torques
 *   tau = the stacked joint torques, N m, held over the period
 *
 * Memory: every pointer the host passes stays valid for the call only; the host owns the
 * buffers and never allocates per step; the library must not keep them.
 * Errors: a function that fails returns a nonzero code and writes a NUL-terminated message
 * (at most err_len bytes, UTF-8) into err; the run ends as a failed check with that message.
 * Threads: one handle is used by one thread at a time; several handles may live at once.
 */
#ifndef DUALARM_CONTROLLER_H
#define DUALARM_CONTROLLER_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The ABI version this header describes. */
#define DUALARM_CONTROLLER_ABI 1u

/* The most diagnostics a controller may ask to have recorded. */
#define DUALARM_MAX_DIAGNOSTICS 32u

/* dualarm_setup.grasp */
#define DUALARM_GRASP_POINT 0u
#define DUALARM_GRASP_RIGID 1u

/* What a controller is created with. */
typedef struct dualarm_setup {
    uint32_t abi;             /* the ABI version the host speaks (DUALARM_CONTROLLER_ABI) */
    uint32_t dim;             /* 2: a planar scenario, 3: a 3-D scenario on a scene */
    uint32_t arms;            /* arms around the object (2 in this version) */
    uint32_t grasp;           /* DUALARM_GRASP_POINT or DUALARM_GRASP_RIGID */
    const uint32_t *joints;   /* joints of each arm, `arms` values */
    uint32_t nx, nv, nf, ntau; /* lengths of x, v, f and tau */
    double dt;                /* control period, s */
    /* The scenario as JSON text (NUL-terminated UTF-8): planar, the scenario file with its
     * model inline (the model file's object in place of its name); 3-D, the scenario file. */
    const char *scenario_json;
    /* 3-D: the scene file as JSON text with each arms[i].file resolved to an absolute path
     * (pkg: and relative names as dualarm reads them), and the scene file's absolute path;
     * NULL for a planar scenario, or for a scene built in code. */
    const char *scene_json;
    const char *scene_file;
} dualarm_setup;

/* The controller's functions. `reset` may be NULL (nothing to reset); `diagnostics` and
 * `record` NULL both (nothing of its own to record) or neither. */
typedef struct dualarm_controller_api {
    uint32_t abi;             /* DUALARM_CONTROLLER_ABI of the header the library was built with */
    uint32_t reserved;        /* 0 */
    /* A new controller for `setup`, or NULL with the reason in err. */
    void *(*create)(const dualarm_setup *setup, char *err, size_t err_len);
    /* Back to the state of a new controller; called before every run. 0 on success. */
    int (*reset)(void *ctl, char *err, size_t err_len);
    /* The torques at time t (s) into tau (ntau values, finite). 0 on success. */
    int (*step)(void *ctl, double t, const double *x, const double *v, const double *f,
                double *tau, char *err, size_t err_len);
    /* Free the controller (never called twice, never with NULL). */
    void (*destroy)(void *ctl);
    /* The names of the values the controller wants recorded in the trace beside the core's
     * diagnostics, asked once after create: at most `max` (DUALARM_MAX_DIAGNOSTICS) pointers
     * to NUL-terminated names (letters, digits, '_'; distinct; valid until destroy) into
     * names, their number into *count. 0 on success. */
    int (*diagnostics)(void *ctl, const char **names, uint32_t max, uint32_t *count, char *err,
                       size_t err_len);
    /* The values of those diagnostics for the step just taken (count of them, in the order of
     * the names), called after every successful step. 0 on success. */
    int (*record)(void *ctl, double *values, char *err, size_t err_len);
} dualarm_controller_api;

/* Exported whatever the library's default visibility (-fvisibility=hidden). */
#if defined(_WIN32)
#define DUALARM_CONTROLLER_EXPORT __declspec(dllexport)
#elif defined(__GNUC__)
#define DUALARM_CONTROLLER_EXPORT __attribute__((visibility("default")))
#else
#define DUALARM_CONTROLLER_EXPORT
#endif

/* The one symbol a controller library exports: its table (static storage, never NULL). */
DUALARM_CONTROLLER_EXPORT const dualarm_controller_api *dualarm_controller(void);

#ifdef __cplusplus
}
#endif

#endif /* DUALARM_CONTROLLER_H */
