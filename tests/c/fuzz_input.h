/* The fuzz harnesses' input reader (tests/c/fuzz_fmi.c, tests/c/fuzz_fmi3.c): the bytes
 * libFuzzer hands over are read as a program, one byte at a time; past its end every
 * read gives 0, so a short input is a valid program whose arguments are all 0. */
#ifndef FUZZ_INPUT_H
#define FUZZ_INPUT_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    const uint8_t *p;
    size_t n;
} Input;

static inline unsigned byte(Input *in)
{
    if (!in->n) return 0;
    in->n--;
    return *in->p++;
}

/* one of `count` choices; 0 when there is nothing to choose from */
static inline unsigned pick(Input *in, unsigned count) { return count ? byte(in) % count : 0; }

static inline uint64_t raw64(Input *in)
{
    uint64_t x = 0;
    int k;
    for (k = 0; k < 8; k++) x = (x << 8) | byte(in);
    return x;
}

#endif
