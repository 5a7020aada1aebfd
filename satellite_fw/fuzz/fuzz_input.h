/*
 * Helpers shared by the libFuzzer targets (satellite_fw/fuzz/fuzz_*.c): a reader over the fuzz
 * input that never fails (bytes past the end read as 0) and FUZZ_CHECK, an oracle that aborts,
 * so libFuzzer records the input as a crash. Header-only, static functions.
 */
#ifndef TFR_FUZZ_INPUT_H
#define TFR_FUZZ_INPUT_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct fz {
    const uint8_t *p;
    size_t n;
};

static inline bool fz_empty(const struct fz *f) { return f->n == 0; }

static inline uint8_t fz_u8(struct fz *f)
{
    if (f->n == 0) return 0;
    f->n--;
    return *f->p++;
}

/* Little-endian. */
static inline uint16_t fz_u16(struct fz *f) { return (uint16_t)(fz_u8(f) | fz_u8(f) << 8); }

static inline uint32_t fz_u32(struct fz *f) { return (uint32_t)fz_u16(f) | (uint32_t)fz_u16(f) << 16; }

/* Copy n bytes (zero-filled past the end of the input); returns how many came from the input. */
static inline size_t fz_bytes(struct fz *f, void *dst, size_t n)
{
    size_t k = n < f->n ? n : f->n;
    memcpy(dst, f->p, k);
    memset((uint8_t *)dst + k, 0, n - k);
    f->p += k;
    f->n -= k;
    return k;
}

#define FUZZ_CHECK(cond)                                                                          \
    do {                                                                                          \
        if (!(cond)) {                                                                            \
            fprintf(stderr, "fuzz oracle failed: %s (%s:%d)\n", #cond, __FILE__, __LINE__);      \
            abort();                                                                              \
        }                                                                                         \
    } while (0)

#endif
