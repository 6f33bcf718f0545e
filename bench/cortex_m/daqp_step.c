/*
 * DAQP's side of the Cortex-M4F comparison (bench/cortex_m/run.sh): what a user of DAQP
 * 0.11.0 (compiled with DAQP_SINGLE_PRECISION: c_float is float) keeps and runs per
 * step for one parametric QP. Its flash (with daqp_qp.c's constant data and DAQP's own
 * objects) and its static RAM are counted as DAQP's; the driver daqp_main.c is not.
 *
 * The QP is DAQP's field form of mpc-gen's parametric QP (built by the bench as
 * bench/benches/step.rs does for DAQP on the host: unit-vector rows of G as simple
 * bounds, +-row pairs merged into two-sided rows, the other rows single-sided, the
 * equality rows DAQP equalities). daqp_qp.h names its sizes and constant arrays: H and
 * A (row-major floats, DAQP variable i is z[perm[i]]), the senses, and the affine maps
 * of theta = (x(k), u(k-1), r window) onto
 *
 *     f      = dq_f0 + F theta          (n values)
 *     bupper = dq_wu + Eu theta          (m values; DAQP_INF where a row has no upper side)
 *     blower = dq_wl + El theta          (m values; -DAQP_INF where it has no lower side)
 *
 * F, Eu and El in compressed rows (float values, 16-bit columns, 32-bit row starts:
 * only the nonzero entries are stored and multiplied).
 *
 *   dq_setup()             setup_daqp once (default settings): the factor of H, M = A R^-1
 *   dq_map(x, u_prev, r)   theta and the three products above
 *   dq_update()            daqp_update_ldp for v and d (the factor and M kept)
 *   dq_solve(&iter)        daqp_solve from the working set the previous solve ended with
 */
#include <stdint.h>
#include <string.h>

#include "api.h"
#include "daqp_qp.h"
#include "utils.h" /* daqp_update_ldp */

typedef char daqp_is_single[(sizeof(c_float) == sizeof(float)) ? 1 : -1];

static c_float f[DQ_N], bupper[DQ_M], blower[DQ_M], sol[DQ_N], lam[DQ_M + 1];
static float theta[DQ_NTHETA];
static DAQPProblem qp;
static DAQPWorkspace work;
static DAQPResult res;

/* out[i] = w[i] + sum of the stored entries of row i times theta. */
static void csr_affine(c_float *out, int rows, const float *w, const uint32_t *start,
                       const uint16_t *col, const float *val)
{
    int i;
    uint32_t p;
    for (i = 0; i < rows; ++i) {
        float s = 0.0f;
        for (p = start[i]; p < start[i + 1]; ++p) {
            s += val[p] * theta[col[p]];
        }
        out[i] = w[i] + s;
    }
}

void dq_map(const float *x, const float *u_prev, const float *r)
{
    memcpy(theta, x, sizeof(float) * DQ_NX);
    memcpy(theta + DQ_NX, u_prev, sizeof(float) * DQ_NU);
    memcpy(theta + DQ_NX + DQ_NU, r, sizeof(float) * DQ_WINDOW);
    csr_affine(f, DQ_N, dq_f0, dq_f_start, dq_f_col, dq_f_val);
    csr_affine(bupper, DQ_M, dq_wu, dq_eu_start, dq_eu_col, dq_eu_val);
    csr_affine(blower, DQ_M, dq_wl, dq_el_start, dq_el_col, dq_el_val);
}

int dq_setup(void)
{
    int flag;
    qp.n = DQ_N;
    qp.m = DQ_M;
    qp.ms = DQ_MS;
    /* DAQP only reads H, A and the senses (setup copies the senses into its workspace). */
    qp.H = (c_float *)(uintptr_t)dq_h;
    qp.A = DQ_M > DQ_MS ? (c_float *)(uintptr_t)dq_a : NULL;
    qp.sense = (int *)(uintptr_t)dq_sense;
    qp.f = f;
    qp.bupper = bupper;
    qp.blower = blower;
    qp.break_points = NULL;
    qp.nh = 0;
    qp.problem_type = 0;
    work.settings = NULL; /* setup_daqp allocates the default settings */
    /* The data at theta = 0, as the host bench sets DAQP up. */
    memset(theta, 0, sizeof theta);
    csr_affine(f, DQ_N, dq_f0, dq_f_start, dq_f_col, dq_f_val);
    csr_affine(bupper, DQ_M, dq_wu, dq_eu_start, dq_eu_col, dq_eu_val);
    csr_affine(blower, DQ_M, dq_wl, dq_el_start, dq_el_col, dq_el_val);
    flag = setup_daqp(&qp, &work, NULL);
    res.x = sol;
    res.lam = lam;
    return flag;
}

int dq_update(void)
{
    return daqp_update_ldp(DAQP_UPDATE_v | DAQP_UPDATE_d, &work, &qp);
}

int dq_solve(int *iter)
{
    daqp_solve(&res, &work);
    *iter = res.iter;
    return res.exitflag;
}

const float *dq_solution(void)
{
    return sol;
}
