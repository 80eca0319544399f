/* Per-instance pseudo-random numbers: xoshiro256** seeded through splitmix64.
 * The generator state is plain data inside the instance, so it is part of every
 * FMU state snapshot and a restored state continues the same sequence. */
#ifndef RNG_H
#define RNG_H

#include <stdint.h>

typedef struct {
    uint64_t s[4];
    double spare;        /* second Box-Muller value */
    int has_spare;
} Rng;

void rng_seed(Rng *r, uint64_t seed);
uint64_t rng_next(Rng *r);
double rng_uniform(Rng *r);   /* in (0, 1) */
double rng_gauss(Rng *r);     /* standard normal */

#endif
