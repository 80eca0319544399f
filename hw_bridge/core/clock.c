/* The core's one clock: CLOCK_MONOTONIC, which Python's time.perf_counter reads on Linux. */
#include <time.h>

#include "hilcore.h"

HC_API double hc_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}
