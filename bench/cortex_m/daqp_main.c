/*
 * The measuring driver of DAQP on the Cortex-M4F (see daqp_step.c and
 * examples/cortex_m/measure.h), along the same replayed closed loop as
 * examples/cortex_m/measure.c (replay.h: x(k) and the reference window per step, as
 * floats). DAQP's u(k-1) is its own previous u (its z entries dq_u_pos), from
 * dq_u_prev0 at k = 0, as the generated controller keeps its own.
 *
 * Each step: dq_map (theta, f, bupper, blower), dq_update, dq_solve, each measured.
 * The heap is DAQP's malloc (newlib's, on the _sbrk below): malloc, calloc, realloc
 * and free are wrapped (-Wl,--wrap=...) to follow the bytes DAQP holds.
 *
 * Output:
 *
 *     calib <ticks of the 2 000 003-instruction loop>
 *     setup <flag> <ticks> <stack bytes>
 *     step <k> <ticks map> <ticks update> <ticks solve> <exitflag> <iterations> <stack> <u>...
 *     heap <peak bytes held (malloc_usable_size)> <bytes requested in all> <frees> <sbrk bytes>
 *     end
 */
#include <malloc.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "daqp_qp.h"
#include "measure.h"
#include "replay.h"

typedef char replay_matches_nx[(REPLAY_NX == DQ_NX) ? 1 : -1];
typedef char replay_matches_window[(REPLAY_WINDOW == DQ_WINDOW) ? 1 : -1];

int dq_setup(void);
void dq_map(const float *x, const float *u_prev, const float *r);
int dq_update(void);
int dq_solve(int *iter);
const float *dq_solution(void);

/* The heap: from the end of .bss up, at most to 256 KB below the top of RAM. */
extern uint32_t __bss_end[], __stack_top[];
static char *brk_now, *brk_max;

void *_sbrk(ptrdiff_t incr);
void *_sbrk(ptrdiff_t incr)
{
    char *prev;
    if (brk_now == NULL) {
        brk_now = (char *)__bss_end;
        brk_max = brk_now;
    }
    if (incr > 0 && (uintptr_t)incr > (uintptr_t)__stack_top - 0x40000u - (uintptr_t)brk_now) {
        return (void *)-1;
    }
    prev = brk_now;
    brk_now += incr;
    if (brk_now > brk_max) {
        brk_max = brk_now;
    }
    return prev;
}

void *__real_malloc(size_t n);
void *__real_calloc(size_t k, size_t n);
void *__real_realloc(void *p, size_t n);
void __real_free(void *p);
void *__wrap_malloc(size_t n);
void *__wrap_calloc(size_t k, size_t n);
void *__wrap_realloc(void *p, size_t n);
void __wrap_free(void *p);

static size_t held, held_peak, asked, frees;

static void *note(void *p, size_t n)
{
    if (p != NULL) {
        held += malloc_usable_size(p);
        asked += n;
        if (held > held_peak) {
            held_peak = held;
        }
    }
    return p;
}

static void unnote(void *p)
{
    if (p != NULL) {
        held -= malloc_usable_size(p);
        ++frees;
    }
}

void *__wrap_malloc(size_t n)
{
    return note(__real_malloc(n), n);
}

void *__wrap_calloc(size_t k, size_t n)
{
    return note(__real_calloc(k, n), k * n);
}

void *__wrap_realloc(void *p, size_t n)
{
    unnote(p);
    return note(__real_realloc(p, n), n);
}

void __wrap_free(void *p)
{
    unnote(p);
    __real_free(p);
}

static char line[128 + 9 * DQ_NU];

int main(void)
{
    unsigned long k;
    uint32_t t0, t1, t2, t3, sp, used;
    int flag, iter, i;
    float u_prev[DQ_NU];
    char *p;
    tick_start();
    p = line;
    memcpy(p, "calib", 5);
    p = m_field(p + 5, (long)tick_calibration());
    m_emit(line, p);

    sp = stack_paint();
    t0 = tick_now();
    flag = dq_setup();
    t1 = tick_now();
    used = stack_used(sp);
    p = line;
    memcpy(p, "setup", 5);
    p = m_field(p + 5, flag);
    p = m_field(p, (long)ticks_between(t0, t1));
    p = m_field(p, (long)used);
    m_emit(line, p);
    if (flag < 0) {
        platform_write("end\n");
        return 1;
    }

    memcpy(u_prev, dq_u_prev0, sizeof u_prev);
    for (k = 0; k < REPLAY_STEPS; ++k) {
        sp = stack_paint();
        t0 = tick_now();
        dq_map(replay_x[k], u_prev, replay_r[k]);
        t1 = tick_now();
        flag = dq_update();
        t2 = tick_now();
        iter = 0;
        if (flag >= 0) {
            flag = dq_solve(&iter);
        }
        t3 = tick_now();
        used = stack_used(sp);
        for (i = 0; i < DQ_NU; ++i) {
            u_prev[i] = dq_solution()[dq_u_pos[i]];
        }
        p = line;
        memcpy(p, "step", 4);
        p = m_field(p + 4, (long)k);
        p = m_field(p, (long)ticks_between(t0, t1));
        p = m_field(p, (long)ticks_between(t1, t2));
        p = m_field(p, (long)ticks_between(t2, t3));
        p = m_field(p, flag);
        p = m_field(p, iter);
        p = m_field(p, (long)used);
        for (i = 0; i < DQ_NU; ++i) {
            p = m_float(p, u_prev[i]);
        }
        m_emit(line, p);
    }
    p = line;
    memcpy(p, "heap", 4);
    p = m_field(p + 4, (long)held_peak);
    p = m_field(p, (long)asked);
    p = m_field(p, (long)frees);
    p = m_field(p, (long)(brk_max - (char *)__bss_end));
    m_emit(line, p);
    platform_write("end\n");
    return 0;
}
