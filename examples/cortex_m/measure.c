/*
 * The measuring driver of one mpc-gen controller on the Cortex-M4F (QEMU's mps2-an386
 * with -icount shift=0; see measure.h): the controller's instructions and stack peak
 * per step, along a closed loop replayed from data. bench/cortex_m/run.sh builds it
 * (with startup.c and link.ld) for the table of BENCHMARKS.md, "On the target:
 * Cortex-M4F under qemu", beside bench/cortex_m/daqp_main.c, which measures DAQP on the
 * same QPs. (main.c is the closed-loop driver whose output tests/cortex_m.rs compares
 * with the host's; this one does not simulate the plant.)
 *
 * measure_data.h (written by the bench) includes the controller's header, defines CTRL(s)
 * and CTRL_M(s) as loop_data.h does for main.c, and includes replay.h: REPLAY_STEPS and
 * per step k the measured state replay_x[k] (REPLAY_NX floats) and the reference window
 * replay_r[k] (REPLAY_WINDOW floats), both the f64 reference engine's closed loop rounded
 * to float, the same arrays that DAQP's driver reads. The controller keeps its own u(k-1)
 * (ws.u_prev), as in the field.
 *
 * Output, one line each:
 *
 *     calib <ticks of the 2 000 003-instruction loop>
 *     init <ticks> <stack bytes>
 *     step <k> <ticks> <status> <iterations> <stack bytes> <u(k) as float bits>... [ws <a> <b>]
 *     ws <sizeof workspace>
 *     end
 *
 * With MEASURE_WORKING_SET defined (by measure_data.h, when the workspace has the field), a
 * step's line ends with "ws" and the QP routine's ws.nact[0] and ws.nact[1] after the
 * step: the size of the working set's kept factor and the updates since it was built
 * (internal fields, printed only to explain the costs).
 *
 * Only <name>_init and <name>_step are inside the measured regions.
 */
#include <stdint.h>
#include <string.h>

#include "measure_data.h"
#include "measure.h"

#define F(s) CTRL(s)
#define M(s) CTRL_M(s)

typedef char real_is_float[(sizeof(F(_real)) == sizeof(float)) ? 1 : -1];
typedef char replay_matches_nx[(REPLAY_NX == M(_NX)) ? 1 : -1];
typedef char replay_matches_window[(REPLAY_WINDOW == M(_WINDOW)) ? 1 : -1];

static F(_workspace) ws;
static F(_real) x[M(_NX)], r[M(_WINDOW)], u[M(_NU)];
static char line[96 + 9 * M(_NU)];

int main(void)
{
    unsigned long k;
    uint32_t a, b, sp, used;
    int st, i;
    char *p;
    tick_start();
    p = line;
    memcpy(p, "calib", 5);
    p = m_field(p + 5, (long)tick_calibration());
    m_emit(line, p);

    memset(&ws, 0xff, sizeof ws);
    sp = stack_paint();
    a = tick_now();
    F(_init)(&ws);
    b = tick_now();
    used = stack_used(sp);
    p = line;
    memcpy(p, "init", 4);
    p = m_field(p + 4, (long)ticks_between(a, b));
    p = m_field(p, (long)used);
    m_emit(line, p);

    for (k = 0; k < REPLAY_STEPS; ++k) {
        memcpy(x, replay_x[k], sizeof x);
        memcpy(r, replay_r[k], sizeof r);
        sp = stack_paint();
        a = tick_now();
        st = F(_step)(&ws, x, r, u);
        b = tick_now();
        used = stack_used(sp);
        p = line;
        memcpy(p, "step", 4);
        p = m_field(p + 4, (long)k);
        p = m_field(p, (long)ticks_between(a, b));
        p = m_field(p, st);
        p = m_field(p, ws.iterations);
        p = m_field(p, (long)used);
        for (i = 0; i < M(_NU); ++i) {
            p = m_float(p, u[i]);
        }
#ifdef MEASURE_WORKING_SET
        memcpy(p, " ws", 3);
        p = m_field(p + 3, ws.nact[0]);
        p = m_field(p, ws.nact[1]);
#endif
        m_emit(line, p);
    }
    p = line;
    memcpy(p, "ws", 2);
    p = m_field(p + 2, (long)sizeof ws);
    m_emit(line, p);
    memcpy(line, "end\n", 5);
    platform_write(line);
    return 0;
}
