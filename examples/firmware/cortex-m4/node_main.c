/* The generated node at the plant on a Cortex-M4F (QEMU, semihosting): a scripted session of
 * samples, received datagrams (genuine, replayed, forged, late, ...) and command queries,
 * written by firmware.py into node_script.h with the frames its Python side encoded.
 *
 * Output, one line per operation, which firmware.py compares with the node's twin
 * (ncsgs.runtime.node.NodeTwin) and decodes with ncsgs.wire:
 *   "sample <status> <frame, 48 bytes in hex>"
 *   "receive <status>"
 *   "command <status> <hex bits of u>"
 * then the refusal counters ("rejected <10 counts>") and "done".
 * With -DBENCH_RECEIVE or -DBENCH_SAMPLE only a few operations run and one node_receive (a
 * genuine command) or one node_sample is bracketed by the instruction-count markers. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "node_script.h"   /* the node's header and names (NODE, NODE_INIT, ...), KEY[16], DESIGN,
                              U0, SAFE_AFTER, N_OPS, ops[] {op, t_us, y, frame}, frames[][48] */

__attribute__((noinline)) void ncsgs_bench_begin(void) { __asm volatile("" ::: "memory"); }
__attribute__((noinline)) void ncsgs_bench_end(void) { __asm volatile("" ::: "memory"); }

static void print_hex(const uint8_t *p, int n)
{
    int i;
    for (i = 0; i < n; ++i) printf("%02x", (unsigned)p[i]);
}

static void print_real(ncsgs_real u)
{
#if NCSGS_SINGLE
    uint32_t bits;
    memcpy(&bits, &u, sizeof bits);
    printf("%08lx", (unsigned long)bits);
#else
    uint64_t bits;
    memcpy(&bits, &u, sizeof bits);      /* two halves: newlib-nano has no %llx */
    printf("%08lx%08lx", (unsigned long)(bits >> 32), (unsigned long)(bits & 0xffffffffu));
#endif
}

int main(void)
{
    NODE node;
    uint8_t frame[NCSGS_FRAME_SIZE];
    uint32_t counts[NCSGS_FRAME_REASONS];
    ncsgs_real u;
    long i;
    int st;
    printf("sizeof_node %u\n", (unsigned)sizeof(NODE));
    if (NODE_INIT(&node, DESIGN, KEY, U0, SAFE_AFTER, 0u) != NCSGS_OK) return 2;
#if defined(BENCH_RECEIVE) || defined(BENCH_SAMPLE)
    (void)print_hex;
    (void)print_real;
    (void)NODE_SAMPLE(&node, ops[0].t_us, ops[0].y, frame);
#ifdef BENCH_SAMPLE
    ncsgs_bench_begin();
    st = NODE_SAMPLE(&node, ops[0].t_us + 10000u, ops[0].y, frame);
    ncsgs_bench_end();
#else
    ncsgs_bench_begin();
    st = NODE_RECEIVE(&node, frames[BENCH_FRAME], NCSGS_FRAME_SIZE, ops[0].t_us + 1000u);
    ncsgs_bench_end();
#endif
    (void)u;
    (void)i;
    (void)counts;
    printf("bench %d\ndone\n", st);
    return 0;
#else
    for (i = 0; i < N_OPS; ++i) {
        const script_op *o = &ops[i];
        if (o->op == OP_SAMPLE) {
            st = NODE_SAMPLE(&node, o->t_us, o->y, frame);
            printf("sample %d ", st);
            print_hex(frame, NCSGS_FRAME_SIZE);
            printf("\n");
        } else if (o->op == OP_RECEIVE) {
            st = NODE_RECEIVE(&node, frames[o->frame], o->len, o->t_us);
            printf("receive %d\n", st);
        } else {
            st = NODE_COMMAND(&node, o->t_us, &u);
            printf("command %d ", st);
            print_real(u);
            printf("\n");
        }
    }
    (void)NODE_REJECTED(&node, counts);
    printf("rejected");
    for (i = 0; i < NCSGS_FRAME_REASONS; ++i) printf(" %lu", (unsigned long)counts[i]);
    printf("\ndone\n");
    return 0;
#endif
}
