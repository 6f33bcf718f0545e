/*
 * A thin wrapper around DAQP's C API for the bench (feature `daqp`), so that the
 * Rust side needs no copy of DAQP's struct layouts. DAQP itself is not part of the
 * repository: bench/fetch_daqp.sh fetches its sources, build.rs compiles them.
 *
 * The problem (DAQP's field form):
 *
 *     min 0.5 x'Hx + f'x  s.t.  blower[i] <= x_i <= bupper[i]      (i < ms)
 *                               blower[i] <= A_(i-ms) x <= bupper[i] (ms <= i < m)
 *
 * H (n x n) and A ((m - ms) x n) row-major. The wrapper copies H, A and the senses;
 * f, bupper and blower (n, m, m values) are the caller's, passed to every call.
 */
#include <stdlib.h>
#include <string.h>

#include "api.h"
#include "utils.h"

typedef struct {
    DAQPProblem qp;
    DAQPWorkspace work;
    DAQPResult res;
    double *h;
    double *a;
    int *sense;
    double *lam;
} mpcb_daqp;

double mpcb_daqp_inf(void) { return DAQP_INF; }

/* DAQP's sense of an equality row (active and immutable). */
int mpcb_daqp_sense_eq(void) { return DAQP_ACTIVE | DAQP_IMMUTABLE; }

static void *copy(const void *src, size_t bytes)
{
    void *dst = malloc(bytes > 0 ? bytes : 1);
    if (dst != NULL && bytes > 0)
        memcpy(dst, src, bytes);
    return dst;
}

void mpcb_daqp_free(mpcb_daqp *d)
{
    if (d == NULL)
        return;
    if (d->work.sense != NULL) {
        free_daqp_workspace(&d->work);
        free_daqp_ldp(&d->work);
    }
    free(d->h);
    free(d->a);
    free(d->sense);
    free(d->lam);
    free(d);
}

/*
 * Sets DAQP up once (Cholesky factor of H, M = A R^-1, default settings) with the
 * data as they are in f, bupper and blower. *flag gets setup_daqp's return (1 on
 * success; NULL is returned when it is negative).
 */
mpcb_daqp *mpcb_daqp_new(int n, int m, int ms, const double *h, const double *a,
                         const int *sense, double *f, double *bupper, double *blower,
                         int *flag)
{
    mpcb_daqp *d = calloc(1, sizeof(mpcb_daqp));
    size_t ma = (size_t)(m - ms);
    if (d == NULL) {
        *flag = -100;
        return NULL;
    }
    d->h = copy(h, sizeof(double) * (size_t)n * (size_t)n);
    d->a = copy(a, sizeof(double) * ma * (size_t)n);
    d->sense = copy(sense, sizeof(int) * (size_t)m);
    d->lam = calloc((size_t)m + 1, sizeof(double));
    if (d->h == NULL || d->a == NULL || d->sense == NULL || d->lam == NULL) {
        mpcb_daqp_free(d);
        *flag = -100;
        return NULL;
    }
    d->qp.n = n;
    d->qp.m = m;
    d->qp.ms = ms;
    d->qp.H = d->h;
    d->qp.f = f;
    d->qp.A = ma > 0 ? d->a : NULL;
    d->qp.bupper = bupper;
    d->qp.blower = blower;
    d->qp.sense = d->sense;
    d->qp.break_points = NULL;
    d->qp.nh = 0;
    d->qp.problem_type = 0;
    d->work.settings = NULL; /* setup_daqp allocates the default settings */
    *flag = setup_daqp(&d->qp, &d->work, NULL);
    if (*flag < 0) {
        /* setup_daqp has freed its workspace */
        d->work.sense = NULL;
        mpcb_daqp_free(d);
        return NULL;
    }
    d->res.lam = d->lam;
    return d;
}

/*
 * One step: the LDP is updated for the new f (v) and bounds (d) only, so the
 * factor of H and M are reused, and solved from the working set the previous
 * solve ended with (DAQP's warm start). x receives the solution (n values).
 * Returns DAQP's exit flag (or the update's, when it is negative); *iter gets the
 * iterations.
 */
int mpcb_daqp_solve(mpcb_daqp *d, double *f, double *bupper, double *blower, double *x,
                    int *iter)
{
    int flag;
    d->qp.f = f;
    d->qp.bupper = bupper;
    d->qp.blower = blower;
    d->res.x = x;
    flag = daqp_update_ldp(DAQP_UPDATE_v | DAQP_UPDATE_d, &d->work, &d->qp);
    if (flag < 0) {
        *iter = 0;
        return flag;
    }
    daqp_solve(&d->res, &d->work);
    *iter = d->res.iter;
    return d->res.exitflag;
}

/* Drops the warm start (the inequality rows of the working set); the next
 * update forms the working set again from the equality rows. */
void mpcb_daqp_reset(mpcb_daqp *d) { daqp_deactivate_constraints(&d->work); }
