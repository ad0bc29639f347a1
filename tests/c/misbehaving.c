/* A controller library that misbehaves as told at compile time (-DACT=...), for
 * tests/test_compiled.py: each act must end the run as one named failed check (or, for a
 * library that cannot be used, exit 2 before any work), with nothing left behind.
 * Until the act (after AFTER periods, default 0) it holds zero torques. */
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

#ifndef ACT
#define ACT ACT_NONE
#endif
#ifndef AFTER
#define AFTER 0
#endif

typedef struct {
    unsigned ntau;
    long k;
} ctl_t;

static void *create(const dualarm_setup *s, char *err, size_t len) {
    if (ACT == ACT_CREATE_FAILS) {
        snprintf(err, len, "this controller needs a rigid grasp");
        return NULL;
    }
    ctl_t *c = calloc(1, sizeof *c);
    if (!c) {
        snprintf(err, len, "out of memory");
        return NULL;
    }
    c->ntau = s->ntau;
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
    (void)t, (void)x, (void)v, (void)f;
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
    case ACT_HANG:
        for (;;) pause();
    case ACT_NAN:
        tau[c->ntau - 1] = NAN;
        break;
    case ACT_ERROR:
        snprintf(err, len, "joint 3 past its limit");
        return 3;
    default:
        break;
    }
    return 0;
}

static void destroy(void *p) { free(p); }

static const dualarm_controller_api API = {
    ACT == ACT_ABI ? 99u : DUALARM_CONTROLLER_ABI,
    0,
    create,
    reset,
    ACT == ACT_NO_STEP ? NULL : step,
    destroy,
};

const dualarm_controller_api *dualarm_controller(void) { return &API; }
