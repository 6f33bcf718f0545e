/*
 * Two mpc-gen controllers linked into one program (a test of mpc-codegen's
 * tests/c_matrix.rs): both workspaces live side by side and the two closed loops run
 * interleaved, one step of each per sample, through the header API alone.
 *
 * Build with -DCA=<name> -DCA_UPPER=<NAME> -DCA_HEADER="\"<name>.h\"" and the same for
 * CB, plus both generated .c files. Input (stdin), for A then B: the step count and
 * whether the plant has an input and an output disturbance step (decimal), then x0 (NX
 * values), A_p (NX x NX, row-major), B_p (NX x NU), C (NY x NX), Bv (NX x NV), Dv
 * (NY x NV) and per step v(k) (NV), w_u(k) (NU), w_y(k) (NY) as hexadecimal bit patterns
 * of doubles: the closed loop of SPEC section 5 (y measured with an estimator). Output, one line per controller and step:
 *   A|B k status iterations x(k)... u(k)... r(k)...r(k+N)
 * with every real as the bit pattern of a double.
 */
#include <stdio.h>
#include <string.h>

#include CA_HEADER
#include CB_HEADER

/* The longest closed loop the driver runs. */
#define LOOP_MAX_STEPS 2048

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

static int read_hex(double *v)
{
    unsigned long long b;
    if (scanf("%llx", &b) != 1) {
        return 1;
    }
    memcpy(v, &b, sizeof *v);
    return 0;
}

static void print_hex(double v)
{
    unsigned long long b;
    memcpy(&b, &v, sizeof b);
    printf(" %016llx", b);
}

#define CTRL CA
#define CTRL_UPPER CA_UPPER
#define CTRL_TAG "A"
#include "loop.inc"
#undef CTRL
#undef CTRL_UPPER
#undef CTRL_TAG

#define CTRL CB
#define CTRL_UPPER CB_UPPER
#define CTRL_TAG "B"
#include "loop.inc"
#undef CTRL
#undef CTRL_UPPER
#undef CTRL_TAG

int main(void)
{
    unsigned long k, kmax;
    if (sizeof(double) != sizeof(unsigned long long)) {
        return 2;
    }
    if (CAT(CA, _drv_read)() != 0 || CAT(CB, _drv_read)() != 0) {
        fprintf(stderr, "bad input\n");
        return 2;
    }
    kmax = CAT(CA, _drv).steps > CAT(CB, _drv).steps ? CAT(CA, _drv).steps : CAT(CB, _drv).steps;
    for (k = 0; k < kmax; ++k) {
        if (k < CAT(CA, _drv).steps) {
            CAT(CA, _drv_step)(k);
        }
        if (k < CAT(CB, _drv).steps) {
            CAT(CB, _drv_step)(k);
        }
    }
    return fflush(stdout) == 0 ? 0 : 3;
}
