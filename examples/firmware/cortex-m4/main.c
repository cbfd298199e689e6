/* The generated controllers on a Cortex-M4F (QEMU, semihosting) and on the host, from the
 * same source, so that the two outputs can be compared bit for bit.
 *
 * replay: a recorded (y, r, tau) window from closed-loop runs on the nonlinear plant is fed
 *         to step_digital / step_ndc / step_tv / step_robust (told the previous delay).  The controllers are open-loop unstable
 *         (|eig| 1.16 digital, 1.6 tv per step), so a replay amplifies last-bit libm
 *         differences; it is kept short (REPLAY_N).
 * loop:   SEQ_N steps closed through the linearised plant at alpha0, exactly discretised
 *         (Phi, Gd0(tau_k), Gd1(tau_k) recorded from the host, evaluated in double on both
 *         targets): stable, so the outputs stay comparable over the whole run.
 * Output: "<mode> <design> <k> <hex bits of u>", then "done".
 * The plant's generated header and the names of its functions (CTRL, CTRL_INIT, STEP_DIGITAL,
 * ...: the prefix ncsgs_<plant>_) come with sequence.h, which firmware.py writes. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "sequence.h"   /* the plant's header and names; N_DESIGNS, REPLAY_N, rep_y[N_DESIGNS][], rep_r[], rep_tau[N_DESIGNS][];
                           SEQ_N, seq_r[], seq_tau[N_DESIGNS][], plant_phi[4],
                           plant_gd[N_DESIGNS][SEQ_N][4], PLANT_C1, PLANT_X1SS, PLANT_USS */

/* Markers around one step_tv call: the instruction count is taken between them. */
__attribute__((noinline)) void ncsgs_bench_begin(void) { __asm volatile("" ::: "memory"); }
__attribute__((noinline)) void ncsgs_bench_end(void) { __asm volatile("" ::: "memory"); }

static const char *const names[N_DESIGNS] = {"digital", "ndc", "tv", "robust"};

static void print_u(const char *mode, int d, long k, ncsgs_real u)
{
#if NCSGS_SINGLE
    uint32_t bits;
    memcpy(&bits, &u, sizeof bits);
    printf("%s %s %ld %08lx\n", mode, names[d], k, (unsigned long)bits);
#else
    uint64_t bits;
    memcpy(&bits, &u, sizeof bits);      /* two halves: newlib-nano has no %llx */
    printf("%s %s %ld %08lx%08lx\n", mode, names[d], k, (unsigned long)(bits >> 32),
           (unsigned long)(bits & 0xffffffffu));
#endif
}

/* tau: the delay of this command (tv); tau_prev: of the previous one (robust) */
static int step(int d, CTRL *c, ncsgs_real y, ncsgs_real r, ncsgs_real tau,
                ncsgs_real tau_prev, ncsgs_real *u)
{
    if (d == 0) return STEP_DIGITAL(c, y, r, u);
    if (d == 1) return STEP_NDC(c, y, r, u);
    if (d == 2) return STEP_TV(c, y, r, tau, u);
    return STEP_ROBUST(c, y, r, tau_prev, u);
}

int main(void)
{
    CTRL c;
    ncsgs_real u = (ncsgs_real)0;
    long k;
    int d;
    printf("sizeof_ctrl %u real %u\n", (unsigned)sizeof(CTRL),
           (unsigned)sizeof(ncsgs_real));
#ifndef COUNT_ONLY
    for (d = 0; d < N_DESIGNS; ++d) {               /* replay */
        if (CTRL_INIT(&c, rep_y[d][0], rep_r[0]) < 0) return 2;
        for (k = 0; k < REPLAY_N; ++k) {
            const ncsgs_real tp = k ? rep_tau[d][k - 1] : (ncsgs_real)0;
            if (step(d, &c, rep_y[d][k], rep_r[k], rep_tau[d][k], tp, &u) < 0) return 3;
            print_u("replay", d, k, u);
        }
    }
    for (d = 0; d < N_DESIGNS; ++d) {               /* closed loop through the linear plant */
        double x1 = PLANT_X1SS, x2 = 0.0, u_prev = PLANT_USS;
        if (CTRL_INIT(&c, (ncsgs_real)(PLANT_C1 * x1), seq_r[0]) < 0) return 2;
        for (k = 0; k < SEQ_N; ++k) {
            const double *g = plant_gd[d][k];       /* Gd0[2], Gd1[2] of this step */
            double dx1 = x1 - PLANT_X1SS, du, dup;
            const ncsgs_real tp = k ? seq_tau[d][k - 1] : (ncsgs_real)0;
            if (step(d, &c, (ncsgs_real)(PLANT_C1 * x1), seq_r[k], seq_tau[d][k], tp, &u) < 0) {
                return 4;
            }
            print_u("loop", d, k, u);
            du = (double)u - PLANT_USS;
            dup = u_prev - PLANT_USS;
            x1 = PLANT_X1SS + plant_phi[0] * dx1 + plant_phi[1] * x2 + g[2] * dup + g[0] * du;
            x2 = plant_phi[2] * dx1 + plant_phi[3] * x2 + g[3] * dup + g[1] * du;
            u_prev = (double)u;
        }
    }
#else
    (void)print_u;
    if (CTRL_INIT(&c, rep_y[2][0], rep_r[0]) < 0) return 2;
    (void)step(2, &c, rep_y[2][0], rep_r[0], rep_tau[2][0], (ncsgs_real)0, &u);
#endif
    ncsgs_bench_begin();                            /* one step_tv for instruction counting */
    (void)STEP_TV(&c, rep_y[2][1], rep_r[1], rep_tau[2][1], &u);
    ncsgs_bench_end();
    printf("done\n");
    return 0;
}
