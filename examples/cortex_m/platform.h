/*
 * The two services the closed-loop driver (main.c) needs from its platform: write a
 * NUL-terminated string and end the program with a status. On the Cortex-M target they
 * are semihosting calls (startup.c); on the host they are stdio and exit (host.c), so
 * that main.c and the controller are the same C on both sides.
 */
#ifndef MPC_CORTEX_M_PLATFORM_H
#define MPC_CORTEX_M_PLATFORM_H

/* Writes s (no newline added). */
void platform_write(const char *s);

/* Ends the program: status 0 is success, anything else a failure. Does not return. */
void platform_exit(int status);

#endif
