/*
 * Start-up code for a Cortex-M4F (ARMv7E-M with the FPv4-SP unit), bare metal, for the
 * memory map of link.ld (QEMU's mps2-an386: 4 MB of code SRAM at 0x00000000, 4 MB of
 * data SRAM at 0x20000000). It provides
 *
 *   - the vector table (initial stack pointer, reset and fault handlers);
 *   - Reset_Handler: enables the FPU (CPACR) before anything that may touch a floating
 *     point register, copies .data from its load address, zeroes .bss and calls main;
 *   - platform.h on ARM semihosting (SYS_OPEN of ":tt", SYS_WRITE, SYS_EXIT): output
 *     goes to the debugger's standard output (QEMU's stdout; SYS_WRITE0 would go to
 *     its stderr) and the exit status ends the emulator. On a board
 *     without a debugger attached a semihosting call halts the core: replace
 *     platform_write by your UART and platform_exit by a loop.
 *
 * Build it with the rest of the program with -mcpu=cortex-m4 -mthumb
 * -mfpu=fpv4-sp-d16 -mfloat-abi=hard -nostartfiles -T link.ld.
 */
#include <stdint.h>

#include "platform.h"

int main(void);

/* Symbols of link.ld. */
extern uint32_t __data_load[], __data_start[], __data_end[];
extern uint32_t __bss_start[], __bss_end[];
extern uint32_t __stack_top[];

/* Semihosting operations (ARM's "Semihosting for AArch32 and AArch64"). */
#define SYS_OPEN 0x01
#define SYS_WRITE 0x05
#define SYS_EXIT 0x18
#define ADP_STOPPED_APPLICATION_EXIT 0x20026
#define ADP_STOPPED_RUN_TIME_ERROR 0x20023

static uint32_t semihost(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/* The host's standard output: ":tt" opened for writing (mode 4, "w"); 0 before the
   first write. */
static uint32_t tt_handle;
static uint32_t tt_open;

void platform_write(const char *s)
{
    uint32_t block[3];
    uint32_t len = 0;
    while (s[len] != '\0') {
        ++len;
    }
    if (!tt_open) {
        block[0] = (uint32_t)(uintptr_t)":tt";
        block[1] = 4;
        block[2] = 3;
        tt_handle = semihost(SYS_OPEN, block);
        tt_open = 1;
    }
    block[0] = tt_handle;
    block[1] = (uint32_t)(uintptr_t)s;
    block[2] = len;
    (void)semihost(SYS_WRITE, block);
}

void platform_exit(int status)
{
    /* On 32-bit ARM, SYS_EXIT takes the reason itself (not a block): QEMU ends with
       status 0 for ApplicationExit and 1 for any other reason. */
    uintptr_t reason = status == 0 ? ADP_STOPPED_APPLICATION_EXIT : ADP_STOPPED_RUN_TIME_ERROR;
    for (;;) {
        (void)semihost(SYS_EXIT, (const void *)reason);
    }
}

void Reset_Handler(void);
void Default_Handler(void);

void Reset_Handler(void)
{
    uint32_t *src, *dst;
    /* CPACR (0xE000ED88): full access to coprocessors 10 and 11, the FPU. This comes
       first: an instruction that touches a floating-point register before it faults
       (the compiler may turn the two loops below into calls of memcpy and memset). */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    for (src = __data_load, dst = __data_start; dst < __data_end;) {
        *dst++ = *src++;
    }
    for (dst = __bss_start; dst < __bss_end;) {
        *dst++ = 0;
    }
    platform_exit(main());
}

/* Any fault or unexpected interrupt: say so and end with a failure. */
void Default_Handler(void)
{
    platform_write("\nfault: unexpected exception\n");
    platform_exit(1);
}

typedef void (*vector)(void);

/* The vector table: the initial stack pointer, then the 15 system exceptions (the
   interrupts of the board are not used and keep the default handler). */
__attribute__((section(".vectors"), used)) static const vector vectors[16] = {
    (vector)(uintptr_t)__stack_top,
    Reset_Handler,
    Default_Handler, /* NMI */
    Default_Handler, /* HardFault */
    Default_Handler, /* MemManage */
    Default_Handler, /* BusFault */
    Default_Handler, /* UsageFault */
    0, 0, 0, 0,
    Default_Handler, /* SVCall */
    Default_Handler, /* DebugMonitor */
    0,
    Default_Handler, /* PendSV */
    Default_Handler, /* SysTick */
};
