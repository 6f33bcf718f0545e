/*
 * Closed-loop driver of one mpc-gen controller, for a bare-metal Cortex-M target and,
 * unchanged, for the host (the same program on both sides: their outputs must agree
 * bit for bit).
 *
 * loop_data.h names the controller and holds its closed loop (mpc-codegen's
 * tests/cortex_m.rs writes it from the spec's `simulation`): it includes the
 * controller's header, defines CTRL(s) (the controller's prefix pasted to s) and
 * CTRL_M(s) (the same for the upper-case macro prefix), LOOP_STEPS, LOOP_HAS_WU,
 * LOOP_HAS_WY and the plant as double arrays: loop_x0 (NX), loop_ap (NX x NX, row
 * major), loop_bp (NX x NU); with an estimator loop_cy (NY x NX); with measured
 * disturbances loop_bv (NX x NV), loop_dv (NY x NV) and loop_v[k] (NV); with input or
 * output step disturbances loop_wu[k] (NU) or loop_wy[k] (NY).
 *
 * Each step k: the plant's state x(k) (or, with an estimator, its measured output
 * y(k) = C x(k) (+ Dv v(k)) (+ w_y(k))) goes to <name>_step with the reference window
 * of <name>_reference, then the plant moves x(k+1) = A x(k) + B (u(k) (+ w_u(k)))
 * (+ Bv v(k)) in double. One line per step:
 *
 *     k status iterations u(k)... x(k)...
 *
 * u as the 8 hexadecimal digits of each float's bits (or 16 of a double), x as the 16
 * of each double; then "end <steps>". Output and exit go through platform.h.
 */
#include <stdint.h>
#include <string.h>

#include "loop_data.h"
#include "platform.h"

#define F(s) CTRL(s)
#define M(s) CTRL_M(s)

#if M(_HAS_ESTIMATOR)
#define MEAS M(_NY)
#else
#define MEAS M(_NX)
#endif

static F(_workspace) ws;
static F(_real) meas[MEAS], r[M(_WINDOW)], u[M(_NU)];
static double xp[M(_NX)];
/* One output line: k, status, iterations, then up to 17 characters per value. */
static char line[64 + 17 * (M(_NU) + M(_NX))];

static char *put_hex(char *p, uint64_t v, int digits)
{
    int i;
    *p++ = ' ';
    for (i = digits - 1; i >= 0; --i) {
        *p++ = "0123456789abcdef"[(v >> (4 * i)) & 0xf];
    }
    return p;
}

static char *put_dec(char *p, long v)
{
    char tmp[24];
    int n = 0;
    unsigned long a = v < 0 ? 0ul - (unsigned long)v : (unsigned long)v;
    do {
        tmp[n++] = (char)('0' + (int)(a % 10));
        a /= 10;
    } while (a != 0);
    if (v < 0) {
        *p++ = '-';
    }
    while (n > 0) {
        *p++ = tmp[--n];
    }
    return p;
}

static char *put_real(char *p, F(_real) v)
{
    if (sizeof v == 4) {
        uint32_t b;
        memcpy(&b, &v, sizeof b);
        return put_hex(p, b, 8);
    } else {
        uint64_t b;
        memcpy(&b, &v, sizeof b);
        return put_hex(p, b, 16);
    }
}

static char *put_double(char *p, double v)
{
    uint64_t b;
    memcpy(&b, &v, sizeof b);
    return put_hex(p, b, 16);
}

static void step(unsigned long k)
{
    double ax[M(_NX)], bu[M(_NX)], ud[M(_NU)];
    int i, j, st;
    char *p;
#if M(_HAS_ESTIMATOR)
    /* The measured output, each product summed separately. */
    for (i = 0; i < M(_NY); ++i) {
        double cx = 0.0, yi;
        for (j = 0; j < M(_NX); ++j) {
            cx += loop_cy[i * M(_NX) + j] * xp[j];
        }
        yi = cx;
#if M(_NV) > 0
        {
            double dvv = 0.0;
            for (j = 0; j < M(_NV); ++j) {
                dvv += loop_dv[i * M(_NV) + j] * loop_v[k][j];
            }
            yi = cx + dvv;
        }
#endif
#if LOOP_HAS_WY
        yi += loop_wy[k][i];
#endif
        meas[i] = (F(_real))yi;
    }
#else
    for (i = 0; i < M(_NX); ++i) {
        meas[i] = (F(_real))xp[i];
    }
#endif
#if M(_NV) > 0
    {
        F(_real) vk[M(_NV)];
        for (i = 0; i < M(_NV); ++i) {
            vk[i] = (F(_real))loop_v[k][i];
        }
        F(_set_measured)(&ws, vk);
    }
#endif
    F(_reference)(k, r);
    st = F(_step)(&ws, meas, r, u);
    p = put_dec(line, (long)k);
    *p++ = ' ';
    p = put_dec(p, st);
    *p++ = ' ';
    p = put_dec(p, ws.iterations);
    for (i = 0; i < M(_NU); ++i) {
        p = put_real(p, u[i]);
    }
    for (i = 0; i < M(_NX); ++i) {
        p = put_double(p, xp[i]);
    }
    *p++ = '\n';
    *p = '\0';
    platform_write(line);
    /* The plant, the products summed separately. */
    for (i = 0; i < M(_NU); ++i) {
        ud[i] = (double)u[i];
#if LOOP_HAS_WU
        ud[i] += loop_wu[k][i];
#endif
    }
    for (i = 0; i < M(_NX); ++i) {
        ax[i] = 0.0;
        for (j = 0; j < M(_NX); ++j) {
            ax[i] += loop_ap[i * M(_NX) + j] * xp[j];
        }
        bu[i] = 0.0;
        for (j = 0; j < M(_NU); ++j) {
            bu[i] += loop_bp[i * M(_NU) + j] * ud[j];
        }
    }
    for (i = 0; i < M(_NX); ++i) {
        xp[i] = ax[i] + bu[i];
#if M(_NV) > 0
        {
            double bvv = 0.0;
            for (j = 0; j < M(_NV); ++j) {
                bvv += loop_bv[i * M(_NV) + j] * loop_v[k][j];
            }
            xp[i] += bvv;
        }
#endif
    }
}

int main(void)
{
    unsigned long k;
    char *p;
    memcpy(xp, loop_x0, sizeof xp);
    /* Garbage first: init must set every field the step reads. */
    memset(&ws, 0xff, sizeof ws);
    F(_init)(&ws);
    for (k = 0; k < LOOP_STEPS; ++k) {
        step(k);
    }
    memcpy(line, "end", 3);
    p = put_dec(line + 4, (long)LOOP_STEPS);
    line[3] = ' ';
    *p++ = '\n';
    *p = '\0';
    platform_write(line);
    return 0;
}
