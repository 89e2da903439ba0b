/* sha256.h: SHA-256 (FIPS 180-4) for the table checksum (C89, 32-bit words). */
#ifndef TWR_SHA256_H
#define TWR_SHA256_H

#include <stddef.h>

typedef struct {
    unsigned long h[8];    /* 32-bit values in (at least) 32-bit words */
    unsigned char buf[64];
    size_t used;
    unsigned long bits_lo, bits_hi;
} Sha256;

void sha256_init(Sha256 *s);
void sha256_update(Sha256 *s, const void *data, size_t n);
void sha256_hex(Sha256 *s, char out[65]);

#endif
