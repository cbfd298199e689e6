/* step_loop.c's workload on CasADi's own C of the steps (ncsgs.interop.casadi.generate_c).
 *   casadi_loop DESIGN N [PERIOD]   DESIGN in digital|ndc|tv|robust|none; prints ns/step
 * The reference, tau and y as in step_loop.c; the state is CasADi's vector (the C struct's
 * state fields), fed back every sample.  The names come from bench_casadi.h, which
 * bench/measure.py writes. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bench_casadi.h"

typedef int (*casadi_fn)(const double **arg, double **res, long long *iw, double *w, int mem);

int main(int argc, char **argv)
{
    const char *design = argc > 1 ? argv[1] : "tv";
    const long n = argc > 2 ? atol(argv[2]) : 1000000;
    const long period = argc > 3 ? atol(argv[3]) : 50;
    const casadi_fn fn = strcmp(design, "digital") == 0 ? BENCH_STEP(digital)
                       : strcmp(design, "ndc") == 0 ? BENCH_STEP(ndc)
                       : strcmp(design, "robust") == 0 ? BENCH_STEP(robust)
                       : strcmp(design, "none") == 0 ? (casadi_fn)0 : BENCH_STEP(tv);
    static double w[BENCH_WORK], next[BENCH_NSTATE], state[BENCH_NSTATE];
    static long long iw[BENCH_IWORK];
    double y = BENCH_R_LO, u = 0.0, acc = 0.0, r = y, tau = 0.0, status = 0.0;
    const double *arg[4] = {state, &y, &r, &tau};
    double *res[3] = {&u, next, &status};
    const double *iarg[2] = {&y, &r};
    double *ires[2] = {state, &status};
    struct timespec t0, t1;
    unsigned s = 12345u;
    long k;
    BENCH_INIT(iarg, ires, iw, w, 0);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < n; ++k) {
        r = BENCH_R_LO + (period > 0 ? (BENCH_R_HI - BENCH_R_LO) * (double)((k / period) % 2) : 0.0);
        s = s * 1664525u + 1013904223u;                       /* LCG: tau in [0, T) */
        tau = (double)(s >> 8) * (BENCH_TS / 16777216.0);
        if (fn) {
            fn(arg, res, iw, w, 0);     /* digital and ndc take no tau: arg[3] is not read */
            memcpy(state, next, sizeof state);
        } else {
            u = r + tau;                                       /* harness only */
        }
        y += 0.2 * (r - y);
        acc += u;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%s %ld %.3f %g\n", design, n,
           ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / (double)(n ? n : 1),
           acc + status);
    return 0;
}
