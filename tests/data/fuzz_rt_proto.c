/*
 * A bounded, deterministic fuzz of the link's C decoder (generated/birthsim_rt_proto.c), built by
 * tests/test_rt_fuzz.py with -fsanitize=address,undefined -fno-sanitize-recover=all: any read past a
 * datagram, any undefined arithmetic ends the run with the sanitizer's report and a non-zero status.
 *
 *   fuzz_rt_proto N SEED      N datagrams (and as many replay-rule steps), the run's seed
 *
 * Each datagram is copied into a heap block of exactly its length (so that AddressSanitizer sees a
 * read of one byte past it) and decoded as SENSOR and as COMMAND, with the key and without (NULL:
 * no session).  The datagrams, in turn:
 *   0 random bytes of a random length (0 to 200);
 *   1 a valid datagram with 1 to 8 bits flipped;
 *   2 a valid datagram truncated to a random length;
 *   3 a valid datagram with 1 to 64 random bytes appended;
 *   4 a valid datagram with its length field (u16 at 16) set to a random value;
 *   5 a valid datagram with a random header byte (magic, version, type) replaced;
 *   6 a valid datagram with random payload bytes, its CRC and tag made valid again (the decoder must
 *     take any payload bits: NaN, infinities, every flag);
 *   7 a valid datagram as sent.
 * Checked on every one: the result is a known code with a name; without the key nothing is accepted;
 * an accepted datagram has the type's size and encodes back to the same bytes.  The replay rules
 * (birthsim_rt_seqguard) get random (seq, echo) pairs, a fifth of them replays of an earlier pair:
 * every accepted seq is after the last accepted, and no echo 0 is accepted after a non-zero one.
 * The counts by result go to standard output as one JSON line.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "birthsim_rt_proto.h"

static uint64_t rng_state;

static uint64_t next(void)            /* xorshift64*: deterministic from the seed */
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 0x2545F4914F6CDD1DULL;
}

static uint32_t below(uint32_t n) { return n ? (uint32_t)(next() % n) : 0; }

static double any_double(void)
{
    uint64_t v = next();
    double x;
    memcpy(&x, &v, sizeof x);
    return x;
}

static void fail(const char *what, long i)
{
    fprintf(stderr, "fuzz_rt_proto: datagram %ld: %s\n", i, what);
    exit(1);
}

static size_t valid(const uint8_t *key, int sensor, uint8_t *out)
{
    int j;
    if (sensor) {
        birthsim_rt_sensor m;
        m.seq = (uint32_t)next();
        m.t_send = any_double();
        m.flags = (uint16_t)next();
        for (j = 0; j < 4; j++)
            m.volts[j] = any_double();
        m.pose[0] = any_double();
        m.pose[1] = any_double();
        m.tracker_age = any_double();
        m.tracker_seq = (uint32_t)next();
        m.echo_seq = (uint32_t)next();
        return birthsim_rt_encode_sensor(key, &m, out);
    } else {
        birthsim_rt_command c;
        c.seq = (uint32_t)next();
        c.t_send = any_double();
        c.flags = (uint16_t)next();
        for (j = 0; j < 4; j++)
            c.U[j] = any_double();
        c.echo_seq = (uint32_t)next();
        c.loop_state = (uint32_t)next();
        return birthsim_rt_encode_command(key, &c, out);
    }
}

/* CRC and tag of a datagram of the type's size recomputed (protocol._frame's last two steps) */
static void resign(const uint8_t *key, uint8_t *d, size_t n)
{
    uint8_t mac[32];
    size_t body = n - BIRTHSIM_RT_CRC - BIRTHSIM_RT_TAG;
    uint32_t crc = birthsim_crc32(d, body);
    int j;
    for (j = 0; j < 4; j++)
        d[body + (size_t)j] = (uint8_t)(crc >> (8 * j));
    birthsim_hmac_sha256(key, BIRTHSIM_RT_KEY, d, body + BIRTHSIM_RT_CRC, mac);
    memcpy(d + body + BIRTHSIM_RT_CRC, mac, BIRTHSIM_RT_TAG);
}

static long counts[2][BIRTHSIM_RT_N_ERRORS];

static void decode_all(const uint8_t *key, const uint8_t *src, size_t n, long i)
{
    uint8_t *d = malloc(n ? n : 1), again[BIRTHSIM_RT_SENSOR_SIZE];
    birthsim_rt_sensor m;
    birthsim_rt_command c;
    int r;
    if (d == NULL)
        fail("out of memory", i);
    memcpy(d, src, n);
    r = birthsim_rt_decode_sensor(key, d, n, &m);
    if (r < 0 || r >= BIRTHSIM_RT_N_ERRORS || birthsim_rt_error_name(r) == NULL)
        fail("unknown result of decode_sensor", i);
    counts[0][r]++;
    if (r == BIRTHSIM_RT_OK) {
        if (n != BIRTHSIM_RT_SENSOR_SIZE || birthsim_rt_encode_sensor(key, &m, again) != n || memcmp(again, src, n))
            fail("an accepted SENSOR datagram does not encode back to its bytes", i);
    }
    r = birthsim_rt_decode_command(key, d, n, &c);
    if (r < 0 || r >= BIRTHSIM_RT_N_ERRORS)
        fail("unknown result of decode_command", i);
    counts[1][r]++;
    if (r == BIRTHSIM_RT_OK) {
        if (n != BIRTHSIM_RT_COMMAND_SIZE || birthsim_rt_encode_command(key, &c, again) != n || memcmp(again, src, n))
            fail("an accepted COMMAND datagram does not encode back to its bytes", i);
    }
    if (birthsim_rt_decode_sensor(NULL, d, n, &m) == BIRTHSIM_RT_OK ||
        birthsim_rt_decode_command(NULL, d, n, &c) == BIRTHSIM_RT_OK)
        fail("a datagram accepted without a key", i);
    free(d);
}

static void fuzz_guard(long n)
{
    birthsim_rt_seqguard g;
    uint32_t seqs[64], echos[64], last = 0;
    int have = 0, echoed = 0;
    long i;
    memset(&g, 0, sizeof g);
    memset(seqs, 0, sizeof seqs);
    memset(echos, 0, sizeof echos);
    for (i = 0; i < n; i++) {
        uint32_t seq, echo;
        int r, slot = (int)below(64);
        if (below(5) == 0) {                           /* an earlier pair again: a replay */
            seq = seqs[slot];
            echo = echos[slot];
        } else {
            seq = below(4) ? last + below(3) : (uint32_t)next();
            echo = below(3) ? (uint32_t)next() : 0u;
            seqs[slot] = seq;
            echos[slot] = echo;
        }
        r = birthsim_rt_seq_check(&g, seq, echo);
        if (r < 0 || r > 2)
            fail("unknown result of seq_check", i);
        if (r == 0) {
            if ((have && seq <= last) || (echoed && echo == 0))
                fail("the replay rules accepted a seq not after the last or an echo 0 after echoes", i);
            birthsim_rt_seq_accept(&g, seq, echo);
            last = seq;
            have = 1;
            echoed = echoed || echo != 0;
        } else if (!have || (r == 1 && seq > last) || (r == 2 && (!echoed || echo != 0 || seq <= last)))
            fail("the replay rules refused a datagram they must accept", i);
        if (birthsim_rt_next_seq(seq) < seq)
            fail("next_seq wrapped", i);
    }
}

int main(int argc, char **argv)
{
    uint8_t key[BIRTHSIM_RT_KEY], buf[512];
    long n, i, k;
    int j, kind, code;
    char *end;
    if (argc != 3)
        fail("usage: fuzz_rt_proto N SEED", -1);
    n = strtol(argv[1], &end, 10);
    if (*end || n < 1 || n > 100000000L)
        fail("N outside [1, 1e8]", -1);
    rng_state = strtoull(argv[2], &end, 10) * 2654435761u + 0x9E3779B97F4A7C15ULL;
    if (*end)
        fail("SEED is not an integer", -1);
    for (j = 0; j < BIRTHSIM_RT_KEY; j++)
        key[j] = (uint8_t)next();
    for (i = 0; i < n; i++) {
        int sensor = (int)below(2);
        size_t len, full;
        kind = (int)(i % 8);
        full = valid(key, sensor, buf);
        len = full;
        switch (kind) {
        case 0:
            len = below(201);
            for (k = 0; k < (long)len; k++)
                buf[k] = (uint8_t)next();
            if (len >= 4 && below(2)) {              /* often the magic and version, to reach the later checks */
                buf[0] = 'B';
                buf[1] = 'S';
                buf[2] = BIRTHSIM_RT_VERSION;
                buf[3] = (uint8_t)(1 + below(2));
            }
            break;
        case 1:
            for (k = 0, j = (int)(1 + below(8)); k < j; k++)
                buf[below((uint32_t)full)] ^= (uint8_t)(1u << below(8));
            break;
        case 2:
            len = below((uint32_t)full);
            break;
        case 3:
            for (k = 0, j = (int)(1 + below(64)); k < j; k++)
                buf[len++] = (uint8_t)next();
            break;
        case 4:
            buf[16] = (uint8_t)next();
            buf[17] = (uint8_t)(below(4) ? 0 : next());
            break;
        case 5:
            buf[below(4)] = (uint8_t)next();
            break;
        case 6:
            for (k = 0, j = (int)(1 + below(16)); k < j; k++)
                buf[BIRTHSIM_RT_HEADER - 12 + below((uint32_t)(full - BIRTHSIM_RT_HEADER + 12 - BIRTHSIM_RT_CRC -
                                                                BIRTHSIM_RT_TAG))] = (uint8_t)next();
            resign(key, buf, full);
            break;
        default:
            break;
        }
        decode_all(key, buf, len, i);
    }
    fuzz_guard(n);
    printf("{\"n\": %ld, \"sensor\": {", n);
    for (code = 0; code < BIRTHSIM_RT_N_ERRORS; code++)
        printf("%s\"%s\": %ld", code ? ", " : "", birthsim_rt_error_name(code), counts[0][code]);
    printf("}, \"command\": {");
    for (code = 0; code < BIRTHSIM_RT_N_ERRORS; code++)
        printf("%s\"%s\": %ld", code ? ", " : "", birthsim_rt_error_name(code), counts[1][code]);
    printf("}}\n");
    return 0;
}
