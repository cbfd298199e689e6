/* libFuzzer harness for both ends of the wire (build with clang -fsanitize=fuzzer,address,
 * undefined).  The input is a program for one node and one link: each record advances the
 * clock and takes a sample (any y bits), delivers raw bytes (any length, any content),
 * delivers a genuine command answering a recent sample with any u bits and maybe one byte
 * flipped, delivers it again (a replay), or asks for the command in force.  Checked:
 *   - a refused frame leaves the node (the link) byte for byte as it was, but one counter
 *     that grew by one; a misuse (time going back, a NaN sample) changes nothing at all;
 *   - the command in force is always u0, the safe command or an accepted u in [U_MIN, U_MAX];
 *   - every sample frame the node makes is accepted by a link with the same key, once;
 *   - a genuine, untouched command for the newest sample, on time, is accepted.
 * A violation aborts, which libFuzzer reports as a crash. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "ncsgs_ce152_node.h"

#define P NCSGS_CE152_PERIOD_US

static const uint8_t KEY[16] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16};

static void require(int ok)
{
    if (!ok) abort();
}

static uint32_t total(const uint32_t *c)
{
    uint32_t s = 0;
    int i;
    for (i = 0; i < NCSGS_FRAME_REASONS; ++i) s += c[i];
    return s;
}

/* the node refused: nothing moved but one counter, by one */
static void refused_cleanly(const ncsgs_ce152_node *before, const ncsgs_ce152_node *after)
{
    require(memcmp(before, after, offsetof(ncsgs_ce152_node, rejected)) == 0);
    require(total(after->rejected) == total(before->rejected) + 1u);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    ncsgs_ce152_node node, before;
    ncsgs_ce152_link link, link_before;
    ncsgs_ce152_frame sample, last;
    uint8_t frame[NCSGS_FRAME_SIZE], cmd[NCSGS_FRAME_SIZE];
    uint64_t t = 0, t_sample = 0;
    size_t off = 0;
    int st, have_sample = 0, have_cmd = 0, design;
    ncsgs_real u;
    if (size < 2) return 0;
    design = data[0] % NCSGS_CE152_NODE_DESIGNS;
    require(ncsgs_ce152_node_init(&node, design, KEY, (ncsgs_real)0.2, data[1] % 8u, 0u) == NCSGS_OK);
    require(ncsgs_ce152_link_init(&link, KEY, 0u) == NCSGS_OK);
    off = 2;
    while (off + 2 <= size) {
        const uint8_t op = data[off] % 5u, arg = data[off + 1];
        off += 2;
        if (op == 0) {                                   /* a sample, maybe at a bad time */
            double y = 0.3;
            ncsgs_real yr;
            if (off + 8 <= size) {
                memcpy(&y, data + off, sizeof y);
                off += 8;
            }
            yr = (ncsgs_real)(isfinite(y) && fabs(y) < 1e30 ? y : (isnan(y) ? NAN : 0.3));
            before = node;
            st = ncsgs_ce152_node_sample(&node, t + (uint64_t)arg * 100u, yr, frame);
            if (st < 0) {
                require(memcmp(&before, &node, sizeof node) == 0);
                require(st == NCSGS_E_TIME || st == NCSGS_E_NONFINITE);
                continue;
            }
            t += (uint64_t)arg * 100u;
            t_sample = t;
            link_before = link;
            require(ncsgs_ce152_link_receive(&link, frame, sizeof frame, &sample) == NCSGS_OK);
            require(sample.seq + 1u == node.samples && sample.t_us == t_sample);
            link_before = link;
            st = ncsgs_ce152_link_receive(&link, frame, sizeof frame, &last);
            require(st == NCSGS_E_FRAME_STALE && total(link.rejected) == total(link_before.rejected) + 1u);
            have_sample = 1;
        } else if (op == 1) {                            /* raw bytes */
            const size_t len = arg % 80u < size - off ? arg % 80u : size - off;
            ncsgs_ce152_node_command(&node, t, &u);
            before = node;
            st = ncsgs_ce152_node_receive(&node, data + off, len, t);
            if (st < 0) refused_cleanly(&before, &node);
            link_before = link;
            if (ncsgs_ce152_link_receive(&link, data + off, len, &last) < 0) {
                require(memcmp(&link_before, &link, offsetof(ncsgs_ce152_link, rejected)) == 0);
                require(total(link.rejected) == total(link_before.rejected) + 1u);
            }
            off += len;
        } else if (op == 2 && have_sample) {             /* a genuine command, maybe flipped */
            double v = 0.25;
            if (off + 8 <= size) {
                memcpy(&v, data + off, sizeof v);
                off += 8;
            }
            if (!isfinite(v) || fabs(v) > 1e30) v = 0.25;
            require(ncsgs_ce152_link_command(&link, &sample, (ncsgs_real)v, cmd) == NCSGS_OK);
            have_cmd = 1;
            if (arg & 0x80u) cmd[arg % NCSGS_FRAME_SIZE] ^= (uint8_t)(1u << (arg % 8u));
            t += (uint64_t)(arg & 0x3Fu) * 50u;
            ncsgs_ce152_node_command(&node, t, &u);
            before = node;
            st = ncsgs_ce152_node_receive(&node, cmd, sizeof cmd, t);
            if (st < 0) {
                refused_cleanly(&before, &node);
            } else {
                require(node.accepted == sample.seq + 1u);
            }
            if (!(arg & 0x80u) && sample.seq + 1u == node.samples && before.accepted <= sample.seq
                && t - t_sample <= before.deadline_us && (ncsgs_real)v >= NCSGS_CE152_U_MIN
                && (ncsgs_real)v <= NCSGS_CE152_U_MAX && before.n_pending < NCSGS_CE152_NODE_PENDING)
                require(st == (t - t_sample > before.certified_us ? NCSGS_UNCERTIFIED : NCSGS_OK));
            /* accepted beyond the certified delay: flagged and counted once */
            if (st >= 0)
                require(node.uncertified == before.uncertified + (st == NCSGS_UNCERTIFIED ? 1u : 0u));
        } else if (op == 3 && have_cmd) {                /* the same frame again: a replay */
            ncsgs_ce152_node_command(&node, t, &u);
            before = node;
            st = ncsgs_ce152_node_receive(&node, cmd, sizeof cmd, t);
            if (st < 0) refused_cleanly(&before, &node);
        } else {                                         /* the command in force */
            t += (uint64_t)arg * 37u;
            st = ncsgs_ce152_node_command(&node, t, &u);
            require(st == NCSGS_OK || st == NCSGS_SAFE);
            require(isfinite(u) && u >= NCSGS_CE152_U_MIN && u <= NCSGS_CE152_U_MAX);
            require(st == NCSGS_OK || u == NCSGS_CE152_NODE_SAFE_U);
        }
    }
    return 0;
}
