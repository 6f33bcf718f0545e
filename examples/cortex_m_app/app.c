/*
 * A Cortex-M4F application around the generated controller `servo` (servo.yaml: f32,
 * codegen.footprint: small): what you copy into your project, with the controller's two
 * files from `mpc-gen servo.yaml -o build`.
 *
 * Each sample k it measures the state, asks the controller for u(k) and applies it. Here
 * the "plant" is the controller's own model (SERVO_MODEL_A, SERVO_MODEL_B from servo.h,
 * simulated in double from x(0) = 0) so that the program runs alone on QEMU; on a board,
 * read your sensors instead and write u to your actuator. Output and exit go through
 * platform.h: semihosting on the target (../cortex_m/startup.c), stdio on the host
 * (../cortex_m/host.c). One line per step,
 *
 *     k status iterations u(k) x(k)...
 *
 * every number as the hexadecimal digits of its bits (u a float, x doubles), then
 * "end <steps>" and a summary, so that the target's and the host's outputs compare as
 * text. Build (see the Makefile and the README's "On a microcontroller"):
 *
 *     arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
 *         -std=c99 -Os -ffp-contract=off ... app.c build/servo.c ../cortex_m/startup.c
 */
#include <stdint.h>
#include <string.h>

#include "platform.h"
#include "servo.h"

#if SERVO_NV > 0
#error "this application does not feed measured disturbances: call servo_set_measured before servo_step"
#endif

/* The spec's simulation.steps. */
#define APP_STEPS 200ul

/* One controller: all its state. Static, so no stack and no heap. */
static servo_workspace ws;

#if SERVO_HAS_ESTIMATOR
#define APP_MEAS SERVO_NY
#else
#define APP_MEAS SERVO_NX
#endif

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

static char *put_float(char *p, float v)
{
    uint32_t b;
    memcpy(&b, &v, sizeof b);
    return put_hex(p, b, 8);
}

static char *put_double(char *p, double v)
{
    uint64_t b;
    memcpy(&b, &v, sizeof b);
    return put_hex(p, b, 16);
}

int main(void)
{
    static char line[64 + 17 * (SERVO_NU + SERVO_NX)];
    servo_real meas[APP_MEAS], r[SERVO_WINDOW], u[SERVO_NU];
    double x[SERVO_NX], ax[SERVO_NX], bu[SERVO_NX];
    unsigned long k, solved = 0, failed = 0;
    int i, j, status, worst_iter = 0;
    char *p;

    memset(x, 0, sizeof x);
    servo_init(&ws);
    for (k = 0; k < APP_STEPS; ++k) {
        /* Measure: the state (or, for a controller with an estimator, y = C x). */
#if SERVO_HAS_ESTIMATOR
        for (i = 0; i < SERVO_NY; ++i) {
            double y = 0.0;
            for (j = 0; j < SERVO_NX; ++j) {
                y += (double)SERVO_MODEL_C[i * SERVO_NX + j] * x[j];
            }
            meas[i] = (servo_real)y;
        }
#else
        for (i = 0; i < SERVO_NX; ++i) {
            meas[i] = (servo_real)x[i];
        }
#endif
        /* The reference window r(k), ..., r(k+N) of the spec's trajectory. */
        servo_reference(k, r);
        status = servo_step(&ws, meas, r, u);
        /* status 0: solved; 1 and 2: u usable, not guaranteed optimal; negative: a
           failure, u is the previous input clipped to its bounds (servo.h). */
        if (status == SERVO_STATUS_SOLVED) {
            ++solved;
        } else if (status < 0) {
            ++failed;
        }
        if (ws.iterations > worst_iter) {
            worst_iter = ws.iterations;
        }
        p = put_dec(line, (long)k);
        *p++ = ' ';
        p = put_dec(p, status);
        *p++ = ' ';
        p = put_dec(p, ws.iterations);
        for (i = 0; i < SERVO_NU; ++i) {
            p = put_float(p, u[i]);
        }
        for (i = 0; i < SERVO_NX; ++i) {
            p = put_double(p, x[i]);
        }
        *p++ = '\n';
        *p = '\0';
        platform_write(line);
        /* Apply u: x(k+1) = A x(k) + B u(k), in double, each product summed in turn. */
        for (i = 0; i < SERVO_NX; ++i) {
            ax[i] = 0.0;
            for (j = 0; j < SERVO_NX; ++j) {
                ax[i] += (double)SERVO_MODEL_A[i * SERVO_NX + j] * x[j];
            }
            bu[i] = 0.0;
            for (j = 0; j < SERVO_NU; ++j) {
                bu[i] += (double)SERVO_MODEL_B[i * SERVO_NU + j] * (double)u[j];
            }
        }
        for (i = 0; i < SERVO_NX; ++i) {
            x[i] = ax[i] + bu[i];
        }
    }
    memcpy(line, "end ", 4);
    p = put_dec(line + 4, (long)APP_STEPS);
    *p++ = '\n';
    *p = '\0';
    platform_write(line);
    p = put_dec(line, (long)solved);
    memcpy(p, " solved (status 0), ", 20);
    p = put_dec(p + 20, (long)failed);
    memcpy(p, " failed (status < 0), at most ", 30);
    p = put_dec(p + 30, worst_iter);
    memcpy(p, " iterations\n", 13);
    platform_write(line);
    /* The program fails (QEMU exits with 1) when a step failed. */
    return failed == 0 ? 0 : 1;
}
