/* A controller library that does what a test plants at compile time (-DACT=...), for
 * tests/test_compiled.py: each misbehaviour must end the run as one named failed check (or,
 * for a library that cannot be used, exit 2 before any work), with nothing left behind;
 * ACT_CHECK_SETUP refuses any setup or measurement that breaks the header's promises (sizes,
 * texts, a unit quaternion in 3-D). Until the act (after AFTER periods, default 0) it holds
 * zero torques. */
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "dualarm_controller.h"

#define ACT_SEGV 1
#define ACT_ABORT 2
#define ACT_EXIT0 3
#define ACT_HANG 4
#define ACT_NAN 5
#define ACT_ERROR 6
#define ACT_ABI 7
#define ACT_NO_STEP 8
#define ACT_CREATE_FAILS 9
#define ACT_RESET_FAILS 10
#define ACT_NONE 11
#define ACT_CHECK_SETUP 12
#define ACT_DIAG 13         /* records its step count and t */
#define ACT_BAD_NAMES 14    /* names one diagnostic twice */
#define ACT_RECORD_FAILS 15 /* record returns an error */

#ifndef ACT
#define ACT ACT_NONE
#endif
#ifndef AFTER
#define AFTER 0
#endif

typedef struct {
    unsigned ntau, dim;
    long k;
    double t;
} ctl_t;

/* The reason the setup breaks the header's promises, or NULL. */
static const char *setup_broken(const dualarm_setup *s) {
    unsigned pose = s->dim == 3 ? 7 : 3, twist = s->dim == 3 ? 6 : 3;
    unsigned per_hand = (s->dim == 3 ? 3 : 2) * (s->grasp == DUALARM_GRASP_RIGID ? 2 : 1);
    if (s->grasp == DUALARM_GRASP_RIGID && s->dim == 2) per_hand = 3;
    if (s->abi != DUALARM_CONTROLLER_ABI || s->arms != 2) return "abi or arms";
    if (s->dim != 2 && s->dim != 3) return "dim";
    if (s->joints[0] + s->joints[1] != s->ntau) return "joints do not sum to ntau";
    if (s->nx != s->ntau + pose || s->nv != s->ntau + twist) return "nx or nv";
    if (s->nf != 2 * per_hand) return "nf";
    if (!(s->dt > 0.0)) return "dt";
    if (!s->scenario_json || !strstr(s->scenario_json, "\"trajectory\"")) return "scenario_json";
    if (s->dim == 2 && (!strstr(s->scenario_json, "\"arms\"") || s->scene_json || s->scene_file))
        return "planar: the model inline, no scene";
    if (s->dim == 3 && (!s->scene_json || !strstr(s->scene_json, "\"arms\"") || !s->scene_file))
        return "3-D: the scene file's text and path";
    return NULL;
}

static void *create(const dualarm_setup *s, char *err, size_t len) {
    if (ACT == ACT_CREATE_FAILS) {
        snprintf(err, len, "this controller needs a rigid grasp");
        return NULL;
    }
    const char *broken = ACT == ACT_CHECK_SETUP ? setup_broken(s) : NULL;
    if (broken) {
        snprintf(err, len, "setup: %s", broken);
        return NULL;
    }
    ctl_t *c = calloc(1, sizeof *c);
    if (!c) {
        snprintf(err, len, "out of memory");
        return NULL;
    }
    c->ntau = s->ntau;
    c->dim = s->dim;
    return c;
}

static int reset(void *p, char *err, size_t len) {
    ctl_t *c = p;
    c->k = 0;
    if (ACT == ACT_RESET_FAILS) {
        snprintf(err, len, "calibration file missing");
        return 2;
    }
    return 0;
}

static int step(void *p, double t, const double *x, const double *v, const double *f,
                double *tau, char *err, size_t len) {
    ctl_t *c = p;
    (void)v, (void)f;
    c->t = t;
    for (unsigned i = 0; i < c->ntau; i++) tau[i] = 0.0;
    if (c->k++ < AFTER) return 0;
    switch (ACT) {
    case ACT_SEGV: {
        volatile int *nowhere = NULL;
        *nowhere = 1;
        break;
    }
    case ACT_ABORT:
        abort();
    case ACT_EXIT0:
        exit(0);
    case ACT_HANG: {
        /* say so first (the test signals on observed progress), then never return */
        const char *mark = getenv("DUALARM_TEST_MARK");
        FILE *fh = mark ? fopen(mark, "w") : NULL;
        if (fh) fclose(fh);
        for (;;) pause();
    }
    case ACT_NAN:
        tau[c->ntau - 1] = NAN;
        break;
    case ACT_ERROR:
        snprintf(err, len, "joint 3 past its limit");
        return 3;
    case ACT_CHECK_SETUP:
        if (c->dim == 3) {
            const double *q = x + c->ntau + 3;
            double norm = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
            if (fabs(norm - 1.0) > 1e-9) {
                snprintf(err, len, "x: the attitude is not a unit quaternion");
                return 4;
            }
        }
        break;
    default:
        break;
    }
    return 0;
}

static void destroy(void *p) { free(p); }

static int diagnostics(void *p, const char **names, uint32_t max, uint32_t *count, char *err,
                       size_t len) {
    (void)p, (void)err, (void)len;
    if (max < 2) return 1;
    names[0] = "k";
    names[1] = ACT == ACT_BAD_NAMES ? "k" : "t";
    *count = 2;
    return 0;
}

static int record(void *p, double *values, char *err, size_t len) {
    ctl_t *c = p;
    if (ACT == ACT_RECORD_FAILS && c->k > AFTER) {
        snprintf(err, len, "sensor model diverged");
        return 5;
    }
    values[0] = (double)(c->k - 1); /* the step just taken, from 0 */
    values[1] = c->t;
    return 0;
}

#define RECORDS (ACT == ACT_DIAG || ACT == ACT_BAD_NAMES || ACT == ACT_RECORD_FAILS)

static const dualarm_controller_api API = {
    ACT == ACT_ABI ? 99u : DUALARM_CONTROLLER_ABI,
    0,
    create,
    reset,
    ACT == ACT_NO_STEP ? NULL : step,
    destroy,
    RECORDS ? diagnostics : NULL,
    RECORDS ? record : NULL,
};

const dualarm_controller_api *dualarm_controller(void) { return &API; }
