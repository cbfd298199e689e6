/* libFuzzer harness for the generated C API (build with clang -fsanitize=fuzzer,address,undefined).
 * The input is a program: each 25-byte record selects a call and gives three reals (raw bits:
 * every NaN, Inf, subnormal and huge value is reachable) and a flags byte.  Checked invariants:
 * an error leaves the outputs and the controller state byte-for-byte unchanged; a success from
 * finite inputs gives finite outputs, and every command u lies in [U_MIN, U_MAX]; a step's
 * status has only the warning bits, rejects every sample outside [Y_MIN, Y_MAX], and the
 * integral action stays within W_MAX.  A violation aborts, which libFuzzer reports as a crash. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "ncsgs_ce152.h"

static ncsgs_real real_at(const uint8_t *p)
{
    double d;
    memcpy(&d, p, sizeof d);
    return (ncsgs_real)d;
}

static void require(int ok)
{
    if (!ok) abort();
}

static int all_finite(const ncsgs_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(v[i])) return 0;
    return 1;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    ncsgs_ce152_ctrl c, before;
    ncsgs_real out[8], sentinel[8], u;
    size_t off;
    int i, st;
    for (i = 0; i < 8; ++i) sentinel[i] = (ncsgs_real)-7777.0;
    if (ncsgs_ce152_init(&c, (ncsgs_real)0.4, (ncsgs_real)0.4) != NCSGS_OK) abort();
    for (off = 0; off + 25 <= size; off += 25) {
        const uint8_t op = data[off] % 13;
        const ncsgs_real a = real_at(data + off + 1), b = real_at(data + off + 9),
                         t = real_at(data + off + 17);
        const unsigned flags = (unsigned)(data[off] >> 4) & 0xFu;
        const int fin = isfinite(a) && (op != 1 && op != 5 ? 1 : isfinite(t));
        const int step = op >= 6 && op != 9 && op != 10;
        memcpy(out, sentinel, sizeof out);
        memcpy(&before, &c, sizeof c);
        u = (ncsgs_real)-7777.0;
        switch (op) {
        case 0: st = ncsgs_ce152_zoh(a, out, out + 4); break;
        case 1: st = ncsgs_ce152_delay_input(a, t, out, out + 2); break;
        case 2: st = ncsgs_ce152_gains_continuous(a, out, out + 3); break;
        case 3: st = ncsgs_ce152_gains_digital(a, out, out + 3); break;
        case 4: st = ncsgs_ce152_gains_ndc(a, out, out + 4); break;
        case 5: st = ncsgs_ce152_gains_tv(a, t, out, out + 4); break;
        case 6: st = ncsgs_ce152_step_digital_ex(&c, a, b, flags, &u); break;
        case 7: st = ncsgs_ce152_step_ndc_ex(&c, a, b, flags, &u); break;
        case 8: st = ncsgs_ce152_step_tv_ex(&c, a, b, t, flags, &u); break;
        case 9: st = ncsgs_ce152_command_lost(&c); break;
        case 10: st = ncsgs_ce152_init(&c, a, b); break;
        case 11: st = ncsgs_ce152_step_robust_ex(&c, a, b, t, flags, &u); break;
        default: st = ncsgs_ce152_step_tv(&c, a, b, t, &u); break;
        }
        if (op <= 5) {
            /* outputs written: zoh 4+2, delay 2+2, continuous/digital 3+2, ndc/tv 4+3 */
            static const int nk[6] = {4, 2, 3, 3, 4, 4}, nh[6] = {2, 2, 2, 2, 3, 3};
            const int off2 = (op == 0 || op >= 4) ? 4 : (op == 1 ? 2 : 3);
            if (st < 0) {
                require(memcmp(out, sentinel, sizeof out) == 0);
            } else {
                require(fin && all_finite(out, nk[op]) && all_finite(out + off2, nh[op]));
            }
        } else if (step) {
            if (st < 0) {
                require(memcmp(&before, &c, sizeof c) == 0);
                require(u == (ncsgs_real)-7777.0);
            } else {
                const int measured = op == 12 || !(flags & NCSGS_NO_MEASUREMENT);
                require(isfinite(u) && u >= NCSGS_CE152_U_MIN && u <= NCSGS_CE152_U_MAX);
                const int told = op == 8 || op == 11 || op >= 12;   /* tv, robust: a delay */
                require((st & ~(NCSGS_CLAMPED | NCSGS_PREDICTED | NCSGS_REJECTED | NCSGS_UNCERTIFIED)) == 0);
                require(!(st & NCSGS_REJECTED) || (st & NCSGS_PREDICTED));
                /* flagged only when told a delay, and counted once */
                require(!(st & NCSGS_UNCERTIFIED) || told);
                require(c.uncertified == before.uncertified + ((st & NCSGS_UNCERTIFIED) ? 1 : 0));
                if (measured && (a < NCSGS_CE152_Y_MIN || a > NCSGS_CE152_Y_MAX))
                    require(st & NCSGS_REJECTED);
            }
        } else if (op == 10 && st < 0) {
            require(memcmp(&before, &c, sizeof c) == 0);
        }
        require(all_finite(c.dev, 3) && all_finite(c.plan, 2) && isfinite(c.plan_u) && isfinite(c.w) && isfinite(c.alpha));
        require(fabs(c.w) <= NCSGS_CE152_W_MAX);
        require(c.rejects >= 0 && c.rejects <= NCSGS_CE152_REACQUIRE);
        require(c.alpha >= NCSGS_CE152_ALPHA_MIN && c.alpha <= NCSGS_CE152_ALPHA_MAX);
    }
    return 0;
}
