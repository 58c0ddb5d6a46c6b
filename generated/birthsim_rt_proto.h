/*
 * birthsim real-time link, in C: the wire protocol version 2 of src/birthsim/rt/protocol.py
 * (hand-written; copied into generated/ by codegen).  Pure C99: no I/O, no clock, no
 * allocation, so that the C loop (birthsim_rt_main.c), a test through ctypes and an I/O
 * board's firmware share one implementation.
 *
 *   - SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), no external crypto library;
 *   - a constant-time comparison of tags (as Python's hmac.compare_digest);
 *   - CRC-32 (IEEE 802.3, the polynomial of zlib.crc32);
 *   - encoding of SENSOR and COMMAND datagrams; decoding with the checks of
 *     protocol.decode in its order (short, magic, version, type, length, truncated,
 *     oversize, crc, auth), naming the first failure;
 *   - the receiver's replay rules of protocol.SeqGuard and the sender's next_seq.
 *
 * Datagram layout (all little-endian; protocol.py has the field table):
 *   header 20 bytes (magic "BS", version 2, type, seq u32, t_send f64, length u16, flags u16),
 *   payload (SENSOR 64 bytes, COMMAND 40 bytes), crc32 u32 of everything before it,
 *   tag: the first 16 bytes of HMAC-SHA256(key, everything before the tag).
 */
#ifndef BIRTHSIM_RT_PROTO_H
#define BIRTHSIM_RT_PROTO_H

#include <stddef.h>
#include <stdint.h>

#define BIRTHSIM_RT_VERSION 2
#define BIRTHSIM_RT_TYPE_SENSOR 1
#define BIRTHSIM_RT_TYPE_COMMAND 2
#define BIRTHSIM_RT_HEADER 20
#define BIRTHSIM_RT_SENSOR_PAYLOAD 64
#define BIRTHSIM_RT_COMMAND_PAYLOAD 40
#define BIRTHSIM_RT_CRC 4
#define BIRTHSIM_RT_TAG 16                 /* bytes of HMAC-SHA256 kept (128 bits) */
#define BIRTHSIM_RT_KEY 32                 /* the session key (session.KEY_BYTES) */
#define BIRTHSIM_RT_MIN_SIZE (BIRTHSIM_RT_HEADER + BIRTHSIM_RT_CRC + BIRTHSIM_RT_TAG)
#define BIRTHSIM_RT_SENSOR_SIZE (BIRTHSIM_RT_MIN_SIZE + BIRTHSIM_RT_SENSOR_PAYLOAD)
#define BIRTHSIM_RT_COMMAND_SIZE (BIRTHSIM_RT_MIN_SIZE + BIRTHSIM_RT_COMMAND_PAYLOAD)

/* SENSOR flags (protocol.RIG_*) and COMMAND flags (protocol.CMD_*) */
#define BIRTHSIM_RT_RIG_SAFE (1u << 0)
#define BIRTHSIM_RT_RIG_CMD_TIMEOUT (1u << 1)
#define BIRTHSIM_RT_RIG_INTERLOCK (1u << 2)
#define BIRTHSIM_RT_RIG_DIVERGED (1u << 3)
#define BIRTHSIM_RT_RIG_EXIT (1u << 4)
#define BIRTHSIM_RT_CMD_SAFE (1u << 0)

/* Decoding results: 0, or the first check that failed, in protocol.decode's order.  The
 * names (birthsim_rt_error_name) are protocol.ERROR_KINDS, then "auth" (a DROP_KIND). */
enum {
    BIRTHSIM_RT_OK = 0,
    BIRTHSIM_RT_E_SHORT, BIRTHSIM_RT_E_MAGIC, BIRTHSIM_RT_E_VERSION, BIRTHSIM_RT_E_TYPE,
    BIRTHSIM_RT_E_LENGTH, BIRTHSIM_RT_E_TRUNCATED, BIRTHSIM_RT_E_OVERSIZE, BIRTHSIM_RT_E_CRC,
    BIRTHSIM_RT_E_AUTH,
    BIRTHSIM_RT_N_ERRORS
};

typedef struct {
    uint32_t seq;
    double t_send;             /* s, the sender's monotonic clock */
    uint16_t flags;            /* BIRTHSIM_RT_RIG_* */
    double volts[4];           /* V, pressure sensor outputs P_p1, P_n1, P_p2, P_n2 */
    double pose[2];            /* m, (x_c, y_c) of the tracker's latest sample */
    double tracker_age;        /* s */
    uint32_t tracker_seq;
    uint32_t echo_seq;         /* the last valid COMMAND the sender received (0: none) */
} birthsim_rt_sensor;

typedef struct {
    uint32_t seq;
    double t_send;             /* s */
    uint16_t flags;            /* BIRTHSIM_RT_CMD_* */
    double U[4];               /* V, valve set-points U_p1, U_n1, U_p2, U_n2 */
    uint32_t echo_seq;         /* the SENSOR this command was computed from (0: none) */
    uint32_t loop_state;       /* the loop's state code (informative) */
} birthsim_rt_command;

/* The receiver's replay rules of one session (protocol.SeqGuard); zero-initialise it. */
typedef struct {
    uint32_t last;
    int has_last;
    int echoed;
} birthsim_rt_seqguard;

typedef struct {
    uint32_t h[8];
    uint64_t n;                /* bytes hashed so far */
    uint8_t buf[64];
    size_t fill;
} birthsim_sha256_ctx;

void birthsim_sha256_init(birthsim_sha256_ctx *c);
void birthsim_sha256_update(birthsim_sha256_ctx *c, const uint8_t *p, size_t n);
void birthsim_sha256_final(birthsim_sha256_ctx *c, uint8_t out[32]);
void birthsim_sha256(const uint8_t *p, size_t n, uint8_t out[32]);
void birthsim_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *msg, size_t n, uint8_t out[32]);
/* 1 if the n bytes of a and b are equal; its time depends on n only */
int birthsim_ct_equal(const uint8_t *a, const uint8_t *b, size_t n);
uint32_t birthsim_crc32(const uint8_t *p, size_t n);

/* One datagram into out (BIRTHSIM_RT_*_SIZE bytes); returns its size. */
size_t birthsim_rt_encode_sensor(const uint8_t key[BIRTHSIM_RT_KEY], const birthsim_rt_sensor *m, uint8_t *out);
size_t birthsim_rt_encode_command(const uint8_t key[BIRTHSIM_RT_KEY], const birthsim_rt_command *m, uint8_t *out);
/* Decode and authenticate one datagram expected to be of type `expect` (key NULL: no session,
 * every datagram is refused as auth).  Returns BIRTHSIM_RT_OK with *m filled, or the error
 * (then *m holds what was read before the failing check, at least the header from `type` on). */
int birthsim_rt_decode_sensor(const uint8_t *key, const uint8_t *data, size_t n, birthsim_rt_sensor *m);
int birthsim_rt_decode_command(const uint8_t *key, const uint8_t *data, size_t n, birthsim_rt_command *m);
const char *birthsim_rt_error_name(int code);

/* protocol.SeqGuard.check: 0 (accept), 1 (seq not after the last accepted), 2 (echo_seq 0 after
 * non-zero echoes); accept records an accepted datagram. */
int birthsim_rt_seq_check(const birthsim_rt_seqguard *g, uint32_t seq, uint32_t echo_seq);
void birthsim_rt_seq_accept(birthsim_rt_seqguard *g, uint32_t seq, uint32_t echo_seq);
/* protocol.next_seq: +1, held at MAX_SEQ - 1 = 2^32 - 1 (never wraps) */
uint32_t birthsim_rt_next_seq(uint32_t seq);

#endif
