/* One closed loop of two_controllers.c for the controller CTRL (included once per
 * controller with CTRL, CTRL_UPPER and CTRL_TAG defined). */
#define F(s) CAT(CTRL, s)
#define M(s) CAT(CTRL_UPPER, s)

static struct {
    F(_workspace) ws;
    F(_real) x[M(_NX)], r[M(_WINDOW)], u[M(_NU)];
    double xd[M(_NX)], ap[M(_NX) * M(_NX)], bp[M(_NX) * M(_NU)];
    unsigned long steps;
    /* The SPEC section 5 loop: C, Bv, Dv and per step v(k), w_u(k), w_y(k). */
    int has_wu, has_wy;
    double cy[M(_NY) * M(_NX)], bv[M(_NX) * M(_NV) + 1], dv[M(_NY) * M(_NV) + 1];
    double v[LOOP_MAX_STEPS][M(_NV) + 1], wu[LOOP_MAX_STEPS][M(_NU)], wy[LOOP_MAX_STEPS][M(_NY)];
} F(_drv);

static int F(_drv_read_block)(double *out, int len)
{
    int i;
    for (i = 0; i < len; ++i) {
        if (read_hex(&out[i])) {
            return 1;
        }
    }
    return 0;
}

static int F(_drv_read)(void)
{
    int i;
    unsigned long k;
    if (scanf("%lu %d %d", &F(_drv).steps, &F(_drv).has_wu, &F(_drv).has_wy) != 3
        || F(_drv).steps > LOOP_MAX_STEPS) {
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
    if (F(_drv_read_block)(F(_drv).cy, M(_NY) * M(_NX))
        || F(_drv_read_block)(F(_drv).bv, M(_NX) * M(_NV))
        || F(_drv_read_block)(F(_drv).dv, M(_NY) * M(_NV))) {
        return 1;
    }
    for (k = 0; k < F(_drv).steps; ++k) {
        if (F(_drv_read_block)(F(_drv).v[k], M(_NV)) || F(_drv_read_block)(F(_drv).wu[k], M(_NU))
            || F(_drv_read_block)(F(_drv).wy[k], M(_NY))) {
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
#if M(_HAS_ESTIMATOR)
    /* The measured output y = C x (+ Dv v) (+ w_y), each product summed separately. */
    F(_real) y[M(_NY)];
    for (i = 0; i < M(_NY); ++i) {
        double cx = 0.0, dvv = 0.0, yi;
        for (j = 0; j < M(_NX); ++j) {
            cx += F(_drv).cy[i * M(_NX) + j] * F(_drv).xd[j];
        }
        for (j = 0; j < M(_NV); ++j) {
            dvv += F(_drv).dv[i * M(_NV) + j] * F(_drv).v[k][j];
        }
        yi = M(_NV) > 0 ? cx + dvv : cx;
        if (F(_drv).has_wy) {
            yi += F(_drv).wy[k][i];
        }
        y[i] = (F(_real))yi;
    }
#endif
    for (i = 0; i < M(_NX); ++i) {
        F(_drv).x[i] = (F(_real))F(_drv).xd[i];
    }
#if M(_NV) > 0
    {
        F(_real) vk[M(_NV)];
        for (i = 0; i < M(_NV); ++i) {
            vk[i] = (F(_real))F(_drv).v[k][i];
        }
        F(_set_measured)(&F(_drv).ws, vk);
    }
#endif
    F(_reference)(k, F(_drv).r);
#if M(_HAS_ESTIMATOR)
    st = F(_step)(&F(_drv).ws, y, F(_drv).r, F(_drv).u);
#else
    st = F(_step)(&F(_drv).ws, F(_drv).x, F(_drv).r, F(_drv).u);
#endif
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
    /* The plant: x(k+1) = A_p x(k) + B_p (u(k) (+ w_u(k))) (+ Bv v(k)), the products
     * summed separately. */
    for (i = 0; i < M(_NX); ++i) {
        ax[i] = 0.0;
        for (j = 0; j < M(_NX); ++j) {
            ax[i] += F(_drv).ap[i * M(_NX) + j] * F(_drv).xd[j];
        }
        bu[i] = 0.0;
        for (j = 0; j < M(_NU); ++j) {
            const double uj = F(_drv).has_wu ? ud[j] + F(_drv).wu[k][j] : ud[j];
            bu[i] += F(_drv).bp[i * M(_NU) + j] * uj;
        }
    }
    for (i = 0; i < M(_NX); ++i) {
        double bvv = 0.0;
        F(_drv).xd[i] = ax[i] + bu[i];
        for (j = 0; j < M(_NV); ++j) {
            bvv += F(_drv).bv[i * M(_NV) + j] * F(_drv).v[k][j];
        }
        if (M(_NV) > 0) {
            F(_drv).xd[i] += bvv;
        }
    }
}

#undef F
#undef M
