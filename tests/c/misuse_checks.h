/* What the misuse drivers (fmi_misuse.c, fmi3_misuse.c) share: the log their logger
 * collects, and the "ok"/"not ok" lines with the log of a failed check. */
#ifndef MISUSE_CHECKS_H
#define MISUSE_CHECKS_H

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

static char log_text[16384];
static int passed, failed;

/* A logger's message, appended to log_text while it fits. */
static void collect_log(const char *message)
{
    size_t used = strlen(log_text);
    if (used + strlen(message) + 2 < sizeof log_text) {
        strcat(log_text, message);
        strcat(log_text, "\n");
    }
}

static void check(int ok, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    printf("%s - ", ok ? "ok" : "not ok");
    vprintf(fmt, ap);
    printf("\n");
    va_end(ap);
    if (ok) passed++;
    else {
        failed++;
        printf("  log was:\n%s", log_text);
    }
}

static int logged(const char *needle) { return strstr(log_text, needle) != NULL; }

#endif
