/* The generated SipHash-2-4 on the reference's test inputs: key 00 01 .. 0f, messages
 * 00 01 .. (n-1) for n = 0..63.  Prints each MAC as 8 little-endian bytes in hex, which
 * tests/test_wire.py compares with the published vectors (vectors.h of the reference). */
#include <stdio.h>

#include "ncsgs_ce152_node.c"

int main(void)
{
    uint8_t key[16], msg[64];
    uint64_t k[2], mac;
    int i, n;
    for (i = 0; i < 16; ++i) key[i] = (uint8_t)i;
    for (i = 0; i < 64; ++i) msg[i] = (uint8_t)i;
    k[0] = ncsgs_ce152_get(key, 8);
    k[1] = ncsgs_ce152_get(key + 8, 8);
    for (n = 0; n < 64; ++n) {
        mac = ncsgs_ce152_siphash(k, msg, (size_t)n);
        for (i = 0; i < 8; ++i) printf("%02x", (unsigned)((mac >> (8 * i)) & 0xFFu));
        printf("\n");
    }
    return 0;
}
