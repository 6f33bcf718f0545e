/* The host side of platform.h: the same driver and controller, built natively. */
#include <stdio.h>
#include <stdlib.h>

#include "platform.h"

void platform_write(const char *s)
{
    fputs(s, stdout);
}

void platform_exit(int status)
{
    fflush(stdout);
    exit(status);
}
