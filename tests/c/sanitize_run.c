/* Long random-input run of the generated controller under ASan/UBSan.
 * Valid and invalid inputs (NaN, Inf, tau and r out of range, NULL) are mixed;
 * every error must leave the state byte-for-byte unchanged and every
 * success must give a finite u inside [U_MIN, U_MAX].  Exit 0 if all held. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ncsgs_ce152.h"

static uint64_t rng_state = 88172645463325252ull;
static double uniform(void) /* xorshift64 */
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (double)(rng_state >> 11) * (1.0 / 9007199254740992.0);
}

static ncsgs_real pick(double lo, double hi)
{
    double p = uniform();
    if (p < 0.02) return (ncsgs_real)NAN;
    if (p < 0.03) return (ncsgs_real)INFINITY;
    if (p < 0.04) return (ncsgs_real)-INFINITY;
    if (p < 0.10) return (ncsgs_real)(lo - (hi - lo) * uniform());
    return (ncsgs_real)(lo + (hi - lo) * uniform());
}

int main(int argc, char **argv)
{
    long n = argc > 1 ? atol(argv[1]) : 200000, k, bad = 0, errors = 0;
    ncsgs_ce152_ctrl c, saved;
    ncsgs_real u, y = (ncsgs_real)0.3;
    ncsgs_real L[4], H[3], P[4], G[2];
    if (ncsgs_ce152_init(&c, y, (ncsgs_real)0.3) != NCSGS_OK) return 2;
    for (k = 0; k < n; ++k) {
        const int which = (int)(uniform() * 3.0);
        const ncsgs_real r = pick(-0.2, 1.2), tau = pick(0.0, 0.012);
        int st;
        ncsgs_real yy = (uniform() < 0.05) ? pick(-1.0, 2.0) : y + (ncsgs_real)(0.01 * (uniform() - 0.5));
        memcpy(&saved, &c, sizeof c);
        u = (ncsgs_real)-12345.0;
        if (which == 0) st = ncsgs_ce152_step_digital(&c, yy, r, &u);
        else if (which == 1) st = ncsgs_ce152_step_ndc(&c, yy, r, &u);
        else st = ncsgs_ce152_step_tv(&c, yy, r, tau, &u);
        if (st < 0) {
            ++errors;
            if (memcmp(&saved, &c, sizeof c) != 0 || u != (ncsgs_real)-12345.0) ++bad;
        } else if (!isfinite(u) || u < NCSGS_CE152_U_MIN || u > NCSGS_CE152_U_MAX) {
            ++bad;
        } else {
            y = yy;
        }
        if (!isfinite(c.w) || !isfinite(c.dev[0])) ++bad;
        if (k % 97 == 0) {   /* design functions with random (also invalid) arguments */
            (void)ncsgs_ce152_gains_tv(pick(0.0, 1.0), tau, L, H);
            (void)ncsgs_ce152_zoh(pick(0.0, 1.0), P, G);
            if (ncsgs_ce152_gains_tv((ncsgs_real)0.5, tau, NULL, H) != NCSGS_E_NULL) ++bad;
            if (ncsgs_ce152_step_tv(NULL, y, r, tau, &u) != NCSGS_E_NULL) ++bad;
        }
        if (k % 5000 == 0) (void)ncsgs_ce152_init(&c, (ncsgs_real)(uniform()), (ncsgs_real)(uniform()));
    }
    printf("steps %ld errors %ld violations %ld\n", n, errors, bad);
    return bad ? 1 : 0;
}
