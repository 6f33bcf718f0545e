/*
 * What the measuring drivers (measure.c here, bench/cortex_m/daqp_main.c for DAQP) share:
 * a cycle count from SysTick, a stack peak by painting, and number output on platform.h.
 *
 * Instructions. Under `qemu-system-arm -icount shift=0` every guest instruction advances
 * QEMU's virtual clock by exactly 1 ns, and SysTick, clocked from the processor clock
 * (CLKSOURCE = 1; 25 MHz on mps2-an386), counts down once per 40 ns of that clock: one
 * tick per 40 instructions, whatever the host's speed or load. tick_now() reads the
 * 24-bit counter (it wraps every 2^24 ticks, 671 million instructions: far more than one
 * step); ticks_between(a, b) is the number of ticks from a to b. A region of T
 * instructions reads as floor or ceil of T / 40 ticks, so a count is exact to +-40
 * instructions and sums over consecutive regions are exact to 40 in all. QEMU does not
 * model the DWT's CYCCNT (it reads 0). The drivers print a calibration first: a loop
 * of a known 2 000 003 instructions, which must read 50 000 ticks.
 *
 * Stack. stack_paint() fills STACK_PAINT bytes below the caller's stack pointer with a
 * pattern; stack_used(sp) after a call is how many bytes below sp the call wrote (the
 * deepest word that lost the pattern), i.e. the call's stack peak, frames of the
 * functions it called included. A peak of STACK_PAINT bytes means "at least".
 */
#ifndef MPC_CORTEX_M_MEASURE_H
#define MPC_CORTEX_M_MEASURE_H

#include <stdint.h>
#include <string.h>

#include "platform.h"

#ifndef STACK_PAINT
#define STACK_PAINT 49152u
#endif
#define STACK_PATTERN 0xa5c3e11du

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

/* Instructions per SysTick tick under -icount shift=0 on mps2-an386 (25 MHz). */
#define INSN_PER_TICK 40u

static void tick_start(void)
{
    SYST_CSR = 0;
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0; /* any write clears the counter; it reloads on the next tick */
    SYST_CSR = 5; /* ENABLE, CLKSOURCE = processor clock, no interrupt */
}

static inline uint32_t tick_now(void)
{
    return SYST_CVR;
}

/* Ticks from reading a to reading b (the counter counts down). */
static inline uint32_t ticks_between(uint32_t a, uint32_t b)
{
    return (a - b) & 0x00FFFFFFu;
}

/* The ticks of a loop of 2 000 003 instructions (1 000 000 times subs + bne, and the
   mov, the last bne's fall-through is counted in the loop). */
static uint32_t tick_calibration(void)
{
    uint32_t a, b;
    a = tick_now();
    __asm__ volatile("movw r0, #0x4240\n\t"
                     "movt r0, #0xf\n\t"
                     "1: subs r0, r0, #1\n\t"
                     "bne 1b\n\t"
                     "nop\n\t"
                     : : : "r0", "cc");
    b = tick_now();
    return ticks_between(a, b);
}

static inline uint32_t stack_pointer(void)
{
    uint32_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

/* Paints STACK_PAINT bytes below the current stack pointer; returns that pointer. Inline
   and call-free, so that it does not write below its own frame. */
static inline __attribute__((always_inline)) uint32_t stack_paint(void)
{
    uint32_t sp = stack_pointer() & ~3u;
    volatile uint32_t *p = (volatile uint32_t *)(uintptr_t)(sp - STACK_PAINT);
    while ((uint32_t)(uintptr_t)p < sp) {
        *p++ = STACK_PATTERN;
    }
    return sp;
}

/* Bytes below sp written since stack_paint returned sp. */
static uint32_t stack_used(uint32_t sp)
{
    const volatile uint32_t *p = (const volatile uint32_t *)(uintptr_t)(sp - STACK_PAINT);
    while ((uint32_t)(uintptr_t)p < sp && *p == STACK_PATTERN) {
        ++p;
    }
    return sp - (uint32_t)(uintptr_t)p;
}

static char *m_put_dec(char *p, long v)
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

/* " <value>" in decimal. */
static char *m_field(char *p, long v)
{
    *p++ = ' ';
    return m_put_dec(p, v);
}

/* " <8 hexadecimal digits>" of a float's bits. */
static char *m_float(char *p, float v)
{
    uint32_t b;
    int i;
    memcpy(&b, &v, sizeof b);
    *p++ = ' ';
    for (i = 7; i >= 0; --i) {
        *p++ = "0123456789abcdef"[(b >> (4 * i)) & 0xf];
    }
    return p;
}

/* Ends the line at p and writes it from line. */
static void m_emit(char *line, char *p)
{
    *p++ = '\n';
    *p = '\0';
    platform_write(line);
}

#endif
