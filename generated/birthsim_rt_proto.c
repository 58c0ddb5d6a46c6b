/*
 * birthsim real-time link: SHA-256, HMAC-SHA256, CRC-32 and the version 2 datagrams.
 * See birthsim_rt_proto.h; the Python twin is src/birthsim/rt/protocol.py.
 */
#include <string.h>

#include "birthsim_rt_proto.h"

/* ------------------------------------------------------------ SHA-256, FIPS 180-4 section 6.2 */
static const uint32_t K256[64] = {    /* FIPS 180-4 section 4.2.2 */
    0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u, 0xab1c5ed5u,
    0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu, 0x9bdc06a7u, 0xc19bf174u,
    0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu, 0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau,
    0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u, 0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u,
    0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu, 0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u,
    0xa2bfe8a1u, 0xa81a664bu, 0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u,
    0x19a4c116u, 0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
    0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u, 0xc67178f2u};

#define ROTR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))

static void sha256_block(uint32_t h[8], const uint8_t *b)
{
    uint32_t w[64], a, bb, c, d, e, f, g, hh;
    int t;
    for (t = 0; t < 16; t++)
        w[t] = (uint32_t)b[4 * t] << 24 | (uint32_t)b[4 * t + 1] << 16 | (uint32_t)b[4 * t + 2] << 8 | b[4 * t + 3];
    for (t = 16; t < 64; t++) {
        uint32_t s0 = ROTR(w[t - 15], 7) ^ ROTR(w[t - 15], 18) ^ (w[t - 15] >> 3);
        uint32_t s1 = ROTR(w[t - 2], 17) ^ ROTR(w[t - 2], 19) ^ (w[t - 2] >> 10);
        w[t] = w[t - 16] + s0 + w[t - 7] + s1;
    }
    a = h[0]; bb = h[1]; c = h[2]; d = h[3]; e = h[4]; f = h[5]; g = h[6]; hh = h[7];
    for (t = 0; t < 64; t++) {
        uint32_t S1 = ROTR(e, 6) ^ ROTR(e, 11) ^ ROTR(e, 25);
        uint32_t ch = (e & f) ^ (~e & g);
        uint32_t t1 = hh + S1 + ch + K256[t] + w[t];
        uint32_t S0 = ROTR(a, 2) ^ ROTR(a, 13) ^ ROTR(a, 22);
        uint32_t maj = (a & bb) ^ (a & c) ^ (bb & c);
        uint32_t t2 = S0 + maj;
        hh = g; g = f; f = e; e = d + t1; d = c; c = bb; bb = a; a = t1 + t2;
    }
    h[0] += a; h[1] += bb; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += hh;
}

void birthsim_sha256_init(birthsim_sha256_ctx *c)
{
    static const uint32_t H0[8] = {   /* FIPS 180-4 section 5.3.3 */
        0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au, 0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u};
    memcpy(c->h, H0, sizeof H0);
    c->n = 0;
    c->fill = 0;
}

void birthsim_sha256_update(birthsim_sha256_ctx *c, const uint8_t *p, size_t n)
{
    c->n += n;
    while (n > 0) {
        size_t take = 64 - c->fill;
        if (take > n)
            take = n;
        memcpy(c->buf + c->fill, p, take);
        c->fill += take;
        p += take;
        n -= take;
        if (c->fill == 64) {
            sha256_block(c->h, c->buf);
            c->fill = 0;
        }
    }
}

void birthsim_sha256_final(birthsim_sha256_ctx *c, uint8_t out[32])
{
    uint64_t bits = c->n * 8u;          /* FIPS 180-4 section 5.1.1: 1 bit, zeros, 64-bit length */
    uint8_t pad = 0x80, zero = 0, len[8];
    int i;
    uint64_t n_keep = c->n;
    birthsim_sha256_update(c, &pad, 1);
    while (c->fill != 56)
        birthsim_sha256_update(c, &zero, 1);
    for (i = 0; i < 8; i++)
        len[i] = (uint8_t)(bits >> (56 - 8 * i));
    birthsim_sha256_update(c, len, 8);
    c->n = n_keep;
    for (i = 0; i < 8; i++) {
        out[4 * i] = (uint8_t)(c->h[i] >> 24);
        out[4 * i + 1] = (uint8_t)(c->h[i] >> 16);
        out[4 * i + 2] = (uint8_t)(c->h[i] >> 8);
        out[4 * i + 3] = (uint8_t)c->h[i];
    }
}

void birthsim_sha256(const uint8_t *p, size_t n, uint8_t out[32])
{
    birthsim_sha256_ctx c;
    birthsim_sha256_init(&c);
    birthsim_sha256_update(&c, p, n);
    birthsim_sha256_final(&c, out);
}

/* RFC 2104: H(K ^ opad || H(K ^ ipad || m)), K hashed first if longer than the 64-byte block */
void birthsim_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *msg, size_t n, uint8_t out[32])
{
    uint8_t k[64], pad[64], inner[32];
    birthsim_sha256_ctx c;
    int i;
    memset(k, 0, sizeof k);
    if (key_len > 64)
        birthsim_sha256(key, key_len, k);
    else if (key_len > 0)
        memcpy(k, key, key_len);
    for (i = 0; i < 64; i++)
        pad[i] = k[i] ^ 0x36;
    birthsim_sha256_init(&c);
    birthsim_sha256_update(&c, pad, 64);
    birthsim_sha256_update(&c, msg, n);
    birthsim_sha256_final(&c, inner);
    for (i = 0; i < 64; i++)
        pad[i] = k[i] ^ 0x5c;
    birthsim_sha256_init(&c);
    birthsim_sha256_update(&c, pad, 64);
    birthsim_sha256_update(&c, inner, 32);
    birthsim_sha256_final(&c, out);
}

int birthsim_ct_equal(const uint8_t *a, const uint8_t *b, size_t n)
{
    volatile uint8_t d = 0;          /* no early exit: the time says nothing about where they differ */
    size_t i;
    for (i = 0; i < n; i++)
        d |= a[i] ^ b[i];
    return d == 0;
}

/* ------------------------------------------------------------ CRC-32 (reflected 0xEDB88320, zlib's) */
uint32_t birthsim_crc32(const uint8_t *p, size_t n)
{
    static const uint32_t T[16] = {   /* the polynomial's remainders of one nibble */
        0x00000000u, 0x1db71064u, 0x3b6e20c8u, 0x26d930acu, 0x76dc4190u, 0x6b6b51f4u, 0x4db26158u, 0x5005713cu,
        0xedb88320u, 0xf00f9344u, 0xd6d6a3e8u, 0xcb61b38cu, 0x9b64c2b0u, 0x86d3d2d4u, 0xa00ae278u, 0xbdbdf21cu};
    uint32_t c = 0xffffffffu;
    size_t i;
    for (i = 0; i < n; i++) {
        c ^= p[i];
        c = (c >> 4) ^ T[c & 15];
        c = (c >> 4) ^ T[c & 15];
    }
    return c ^ 0xffffffffu;
}

/* ------------------------------------------------------------ little-endian fields */
static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put32(uint8_t *p, uint32_t v) { int i; for (i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i)); }
static void put64(uint8_t *p, uint64_t v) { int i; for (i = 0; i < 8; i++) p[i] = (uint8_t)(v >> (8 * i)); }
static void putf(uint8_t *p, double x) { uint64_t v; memcpy(&v, &x, 8); put64(p, v); }
static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | p[1] << 8); }
static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static uint64_t get64(const uint8_t *p) { return (uint64_t)get32(p) | (uint64_t)get32(p + 4) << 32; }
static double getf(const uint8_t *p) { uint64_t v = get64(p); double x; memcpy(&x, &v, 8); return x; }

/* header, payload already at out + HEADER; then CRC and tag (protocol._frame) */
static size_t frame(const uint8_t *key, uint8_t type, uint32_t seq, double t_send, uint16_t flags, size_t n_payload,
                    uint8_t *out)
{
    uint8_t mac[32];
    size_t body = BIRTHSIM_RT_HEADER + n_payload;
    out[0] = 'B';
    out[1] = 'S';
    out[2] = BIRTHSIM_RT_VERSION;
    out[3] = type;
    put32(out + 4, seq);
    putf(out + 8, t_send);
    put16(out + 16, (uint16_t)n_payload);
    put16(out + 18, flags);
    put32(out + body, birthsim_crc32(out, body));
    birthsim_hmac_sha256(key, BIRTHSIM_RT_KEY, out, body + BIRTHSIM_RT_CRC, mac);
    memcpy(out + body + BIRTHSIM_RT_CRC, mac, BIRTHSIM_RT_TAG);
    return body + BIRTHSIM_RT_CRC + BIRTHSIM_RT_TAG;
}

size_t birthsim_rt_encode_sensor(const uint8_t key[BIRTHSIM_RT_KEY], const birthsim_rt_sensor *m, uint8_t *out)
{
    uint8_t *p = out + BIRTHSIM_RT_HEADER;
    int i;
    for (i = 0; i < 4; i++)
        putf(p + 8 * i, m->volts[i]);
    putf(p + 32, m->pose[0]);
    putf(p + 40, m->pose[1]);
    putf(p + 48, m->tracker_age);
    put32(p + 56, m->tracker_seq);
    put32(p + 60, m->echo_seq);
    return frame(key, BIRTHSIM_RT_TYPE_SENSOR, m->seq, m->t_send, m->flags, BIRTHSIM_RT_SENSOR_PAYLOAD, out);
}

size_t birthsim_rt_encode_command(const uint8_t key[BIRTHSIM_RT_KEY], const birthsim_rt_command *m, uint8_t *out)
{
    uint8_t *p = out + BIRTHSIM_RT_HEADER;
    int i;
    for (i = 0; i < 4; i++)
        putf(p + 8 * i, m->U[i]);
    put32(p + 32, m->echo_seq);
    put32(p + 36, m->loop_state);
    return frame(key, BIRTHSIM_RT_TYPE_COMMAND, m->seq, m->t_send, m->flags, BIRTHSIM_RT_COMMAND_PAYLOAD, out);
}

/* protocol.decode's checks, in its order; the payload is at data + HEADER when it returns OK */
static int check(const uint8_t *key, const uint8_t *data, size_t n, int expect, uint32_t *seq, double *t_send,
                 uint16_t *flags)
{
    size_t want, total, end;
    uint8_t mac[32];
    int type;
    if (n < BIRTHSIM_RT_MIN_SIZE)
        return BIRTHSIM_RT_E_SHORT;
    if (data[0] != 'B' || data[1] != 'S')
        return BIRTHSIM_RT_E_MAGIC;
    if (data[2] != BIRTHSIM_RT_VERSION)
        return BIRTHSIM_RT_E_VERSION;
    type = data[3];
    *seq = get32(data + 4);
    *t_send = getf(data + 8);
    *flags = get16(data + 18);
    if (type != expect)
        return BIRTHSIM_RT_E_TYPE;
    want = type == BIRTHSIM_RT_TYPE_SENSOR ? BIRTHSIM_RT_SENSOR_PAYLOAD : BIRTHSIM_RT_COMMAND_PAYLOAD;
    if (get16(data + 16) != want)
        return BIRTHSIM_RT_E_LENGTH;
    total = BIRTHSIM_RT_MIN_SIZE + want;
    if (n < total)
        return BIRTHSIM_RT_E_TRUNCATED;
    if (n > total)
        return BIRTHSIM_RT_E_OVERSIZE;
    if (get32(data + BIRTHSIM_RT_HEADER + want) != birthsim_crc32(data, BIRTHSIM_RT_HEADER + want))
        return BIRTHSIM_RT_E_CRC;
    if (key == NULL)
        return BIRTHSIM_RT_E_AUTH;
    end = BIRTHSIM_RT_HEADER + want + BIRTHSIM_RT_CRC;
    birthsim_hmac_sha256(key, BIRTHSIM_RT_KEY, data, end, mac);
    if (!birthsim_ct_equal(mac, data + end, BIRTHSIM_RT_TAG))
        return BIRTHSIM_RT_E_AUTH;
    return BIRTHSIM_RT_OK;
}

int birthsim_rt_decode_sensor(const uint8_t *key, const uint8_t *data, size_t n, birthsim_rt_sensor *m)
{
    const uint8_t *p = data + BIRTHSIM_RT_HEADER;
    int i, err = check(key, data, n, BIRTHSIM_RT_TYPE_SENSOR, &m->seq, &m->t_send, &m->flags);
    if (err)
        return err;
    for (i = 0; i < 4; i++)
        m->volts[i] = getf(p + 8 * i);
    m->pose[0] = getf(p + 32);
    m->pose[1] = getf(p + 40);
    m->tracker_age = getf(p + 48);
    m->tracker_seq = get32(p + 56);
    m->echo_seq = get32(p + 60);
    return BIRTHSIM_RT_OK;
}

int birthsim_rt_decode_command(const uint8_t *key, const uint8_t *data, size_t n, birthsim_rt_command *m)
{
    const uint8_t *p = data + BIRTHSIM_RT_HEADER;
    int i, err = check(key, data, n, BIRTHSIM_RT_TYPE_COMMAND, &m->seq, &m->t_send, &m->flags);
    if (err)
        return err;
    for (i = 0; i < 4; i++)
        m->U[i] = getf(p + 8 * i);
    m->echo_seq = get32(p + 32);
    m->loop_state = get32(p + 36);
    return BIRTHSIM_RT_OK;
}

const char *birthsim_rt_error_name(int code)
{
    static const char *const NAMES[BIRTHSIM_RT_N_ERRORS] = {
        "ok", "short", "magic", "version", "type", "length", "truncated", "oversize", "crc", "auth"};
    return code >= 0 && code < BIRTHSIM_RT_N_ERRORS ? NAMES[code] : "unknown";
}

int birthsim_rt_seq_check(const birthsim_rt_seqguard *g, uint32_t seq, uint32_t echo_seq)
{
    if (g->has_last && seq <= g->last)
        return 1;
    if (g->echoed && echo_seq == 0)
        return 2;
    return 0;
}

void birthsim_rt_seq_accept(birthsim_rt_seqguard *g, uint32_t seq, uint32_t echo_seq)
{
    g->last = seq;
    g->has_last = 1;
    g->echoed = g->echoed || echo_seq != 0;
}

uint32_t birthsim_rt_next_seq(uint32_t seq)
{
    return seq == UINT32_MAX ? seq : seq + 1;
}
