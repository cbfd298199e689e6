/* Tight loop over one per-sample controller of the generated C, for timing and callgrind.
 *   step_loop DESIGN N [PERIOD]   DESIGN in digital|ndc|tv|robust|none; prints ns/step
 *                                 (CLOCK_MONOTONIC).
 * "none" runs the same loop without the controller call: the harness's own cost, which
 * bench/suite.py subtracts from the instruction counts.
 * The reference moves between 0.3 and 0.4 every PERIOD samples (default 50: the reference
 * plan then moves about half of the time; 0: r stays at 0.3 and only tau changes, the
 * steady state) and tau changes every sample, as on a real network; y follows a
 * first-order response so the controller sees a live loop.  The plant's names, T and the two
 * reference levels (30 % and 40 % of its design range) come from bench_plant.h, which
 * bench/suite.py writes from the model card. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bench_plant.h"

int main(int argc, char **argv)
{
    const char *design = argc > 1 ? argv[1] : "tv";
    const long n = argc > 2 ? atol(argv[2]) : 1000000;
    const long period = argc > 3 ? atol(argv[3]) : 50;
    const int d = strcmp(design, "digital") == 0 ? 0 : strcmp(design, "ndc") == 0 ? 1
                : strcmp(design, "none") == 0 ? 3 : strcmp(design, "robust") == 0 ? 4 : 2;
    BENCH(ctrl) c;
    ncsgs_real y = (ncsgs_real)BENCH_R_LO, u = (ncsgs_real)0, acc = (ncsgs_real)0;
    struct timespec t0, t1;
    unsigned s = 12345u;
    long k;
    BENCH(init)(&c, y, y);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < n; ++k) {
        const ncsgs_real r = (ncsgs_real)(BENCH_R_LO + (period > 0 ? (BENCH_R_HI - BENCH_R_LO)
                                                             * (double)((k / period) % 2) : 0.0));
        ncsgs_real tau;
        s = s * 1664525u + 1013904223u;                       /* LCG: tau in [0, T) */
        tau = (ncsgs_real)((double)(s >> 8) * (BENCH_TS / 16777216.0));
        if (d == 0) BENCH(step_digital)(&c, y, r, &u);
        else if (d == 1) BENCH(step_ndc)(&c, y, r, &u);
        else if (d == 2) BENCH(step_tv)(&c, y, r, tau, &u);
        else if (d == 4) BENCH(step_robust)(&c, y, r, tau, &u);   /* tau as tau_prev */
        else u = r + tau;                                      /* harness only */
        y += (ncsgs_real)0.2 * (r - y);
        acc += u;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%s %ld %.3f %g\n", design, n,
           ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / (double)(n ? n : 1),
           (double)acc);
    return 0;
}
