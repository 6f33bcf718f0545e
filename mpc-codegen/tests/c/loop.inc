/* One closed loop of two_controllers.c for the controller CTRL (included once per
 * controller with CTRL, CTRL_UPPER and CTRL_TAG defined). */
#define F(s) CAT(CTRL, s)
#define M(s) CAT(CTRL_UPPER, s)

static struct {
    F(_workspace) ws;
    F(_real) x[M(_NX)], r[M(_WINDOW)], u[M(_NU)];
    double xd[M(_NX)], ap[M(_NX) * M(_NX)], bp[M(_NX) * M(_NU)];
    unsigned long steps;
} F(_drv);

static int F(_drv_read)(void)
{
    int i;
    if (scanf("%lu", &F(_drv).steps) != 1) {
        return 1;
    }
    for (i = 0; i < M(_NX); ++i) {
        if (read_hex(&F(_drv).xd[i])) {
            return 1;
        }
    }
    for (i = 0; i < M(_NX) * M(_NX); ++i) {
        if (read_hex(&F(_drv).ap[i])) {
            return 1;
        }
    }
    for (i = 0; i < M(_NX) * M(_NU); ++i) {
        if (read_hex(&F(_drv).bp[i])) {
            return 1;
        }
    }
    /* Garbage first: init must set everything the step reads. */
    memset(&F(_drv).ws, 0xff, sizeof F(_drv).ws);
    F(_init)(&F(_drv).ws);
    return 0;
}

static void F(_drv_step)(unsigned long k)
{
    double ax[M(_NX)], bu[M(_NX)], ud[M(_NU)];
    int i, j, st;
    for (i = 0; i < M(_NX); ++i) {
        F(_drv).x[i] = (F(_real))F(_drv).xd[i];
    }
    F(_reference)(k, F(_drv).r);
    st = F(_step)(&F(_drv).ws, F(_drv).x, F(_drv).r, F(_drv).u);
    printf("%s %lu %d %d", CTRL_TAG, k, st, F(_drv).ws.iterations);
    for (i = 0; i < M(_NX); ++i) {
        print_hex(F(_drv).xd[i]);
    }
    for (i = 0; i < M(_NU); ++i) {
        ud[i] = (double)F(_drv).u[i];
        print_hex(ud[i]);
    }
    for (i = 0; i < M(_WINDOW); ++i) {
        print_hex((double)F(_drv).r[i]);
    }
    printf("\n");
    /* The plant: x(k+1) = A_p x(k) + B_p u(k), the two products summed separately. */
    for (i = 0; i < M(_NX); ++i) {
        ax[i] = 0.0;
        for (j = 0; j < M(_NX); ++j) {
            ax[i] += F(_drv).ap[i * M(_NX) + j] * F(_drv).xd[j];
        }
        bu[i] = 0.0;
        for (j = 0; j < M(_NU); ++j) {
            bu[i] += F(_drv).bp[i * M(_NU) + j] * ud[j];
        }
    }
    for (i = 0; i < M(_NX); ++i) {
        F(_drv).xd[i] = ax[i] + bu[i];
    }
}

#undef F
#undef M
