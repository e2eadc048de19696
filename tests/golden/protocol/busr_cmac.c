/* Hand-written C, copied unchanged into every protocol build by codegen/protocol_gen.py (nothing in
 * it depends on busr/protocol/spec.py).  Edit it here: codegen/c/busr_cmac.c.
 *
 * AES-128 (FIPS 197) and CMAC (NIST SP 800-38B) for the authenticated command mode.  Written for
 * the firmware: no heap, no tables indexed by secret data and no branch on the key, the message
 * or the MAC (the S-box is computed: inversion in GF(2^8) as x^254, four bytes at a time, then
 * the affine map; squarings as linear maps), and the MAC comparison takes the same time whatever
 * the bytes.
 * Mirrors busr/protocol/secoc.py (the cryptography package's AES-CMAC).
 */
#include "busr_protocol.h"

/* GF(2^8) products of four byte lanes (AES polynomial x^8 + x^4 + x^3 + x + 1). */
static uint32_t xtime4(uint32_t a)
{
    return ((a & 0x7F7F7F7Fu) << 1) ^ (((a >> 7) & 0x01010101u) * 0x1Bu);
}

static uint32_t gf_mul4(uint32_t a, uint32_t b) /* unrolled: the inner loop of every S-box */
{
    uint32_t p = a & ((b & 0x01010101u) * 0xFFu);
    a = xtime4(a);
    p ^= a & (((b >> 1) & 0x01010101u) * 0xFFu);
    a = xtime4(a);
    p ^= a & (((b >> 2) & 0x01010101u) * 0xFFu);
    a = xtime4(a);
    p ^= a & (((b >> 3) & 0x01010101u) * 0xFFu);
    a = xtime4(a);
    p ^= a & (((b >> 4) & 0x01010101u) * 0xFFu);
    a = xtime4(a);
    p ^= a & (((b >> 5) & 0x01010101u) * 0xFFu);
    a = xtime4(a);
    p ^= a & (((b >> 6) & 0x01010101u) * 0xFFu);
    a = xtime4(a);
    return p ^ (a & (((b >> 7) & 0x01010101u) * 0xFFu));
}

/* GF(2^8) squares of four byte lanes: squaring is linear, so the square is the XOR of the squares
 * of the set bits (bit i -> x^(2i) mod the polynomial), selected with masks. */
static uint32_t gf_sq4(uint32_t a)
{
    uint32_t p = 0u;
    p ^= 0x01010101u & ((a & 0x01010101u) * 0xFFu);
    p ^= 0x04040404u & (((a >> 1) & 0x01010101u) * 0xFFu);
    p ^= 0x10101010u & (((a >> 2) & 0x01010101u) * 0xFFu);
    p ^= 0x40404040u & (((a >> 3) & 0x01010101u) * 0xFFu);
    p ^= 0x1B1B1B1Bu & (((a >> 4) & 0x01010101u) * 0xFFu);
    p ^= 0x6C6C6C6Cu & (((a >> 5) & 0x01010101u) * 0xFFu);
    p ^= 0xABABABABu & (((a >> 6) & 0x01010101u) * 0xFFu);
    p ^= 0x9A9A9A9Au & (((a >> 7) & 0x01010101u) * 0xFFu);
    return p;
}

/* every byte lane rotated left by k (1..7) */
static uint32_t rotl_lanes(uint32_t x, unsigned k)
{
    uint32_t hi = 0x01010101u * ((0xFFu << k) & 0xFFu);
    uint32_t lo = 0x01010101u * (0xFFu >> (8u - k));
    return ((x << k) & hi) | ((x >> (8u - k)) & lo);
}

/* the AES S-box of four bytes: inverse (x^254, 0 -> 0), then the affine map */
static uint32_t sub_word(uint32_t x)
{
    uint32_t x2 = gf_sq4(x);
    uint32_t x3 = gf_mul4(x2, x);
    uint32_t x12 = gf_sq4(gf_sq4(x3));
    uint32_t x15 = gf_mul4(x12, x3);
    uint32_t x240 = gf_sq4(gf_sq4(gf_sq4(gf_sq4(x15))));
    uint32_t inv = gf_mul4(gf_mul4(x240, x12), x2);
    return inv ^ rotl_lanes(inv, 1u) ^ rotl_lanes(inv, 2u) ^ rotl_lanes(inv, 3u) ^ rotl_lanes(inv, 4u)
           ^ 0x63636363u;
}

static uint32_t load32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void store32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)(v >> 24);
}

static uint8_t xtime(uint8_t x)
{
    return (uint8_t)((uint8_t)(x << 1) ^ (uint8_t)(0x1Bu & (0u - (unsigned)(x >> 7))));
}

void busr_aes128_encrypt(const busr_cmac_key_t *k, const uint8_t in[16], uint8_t out[16])
{
    uint8_t s[16];
    uint8_t t[16];
    unsigned i;
    unsigned r;
    unsigned c;
    for (i = 0u; i < 16u; i++) {
        s[i] = (uint8_t)(in[i] ^ k->rk[i]);
    }
    for (r = 1u; r <= 10u; r++) {
        for (c = 0u; c < 4u; c++) { /* SubBytes, one column (4 bytes) at a time */
            store32(&s[4u * c], sub_word(load32(&s[4u * c])));
        }
        for (i = 0u; i < 16u; i++) { /* ShiftRows: row i % 4 rotated left by i % 4 */
            t[i] = s[(i + 4u * (i % 4u)) % 16u];
        }
        if (r < 10u) {
            for (c = 0u; c < 4u; c++) { /* MixColumns */
                uint8_t *a = &t[4u * c];
                uint8_t all = (uint8_t)(a[0] ^ a[1] ^ a[2] ^ a[3]);
                uint8_t a0 = a[0];
                a[0] = (uint8_t)(a[0] ^ all ^ xtime((uint8_t)(a[0] ^ a[1])));
                a[1] = (uint8_t)(a[1] ^ all ^ xtime((uint8_t)(a[1] ^ a[2])));
                a[2] = (uint8_t)(a[2] ^ all ^ xtime((uint8_t)(a[2] ^ a[3])));
                a[3] = (uint8_t)(a[3] ^ all ^ xtime((uint8_t)(a[3] ^ a0)));
            }
        }
        for (i = 0u; i < 16u; i++) {
            s[i] = (uint8_t)(t[i] ^ k->rk[16u * r + i]);
        }
    }
    for (i = 0u; i < 16u; i++) {
        out[i] = s[i];
    }
}

/* one bit left over the 128-bit block, 0x87 folded in when the top bit falls out (constant time) */
static void dbl(const uint8_t in[16], uint8_t out[16])
{
    uint8_t carry = (uint8_t)(0u - (unsigned)(in[0] >> 7));
    unsigned i;
    for (i = 0u; i < 15u; i++) {
        out[i] = (uint8_t)((uint8_t)(in[i] << 1) | (in[i + 1u] >> 7));
    }
    out[15] = (uint8_t)((uint8_t)(in[15] << 1) ^ (carry & 0x87u));
}

void busr_cmac_init(busr_cmac_key_t *k, const uint8_t key[16])
{
    static const uint8_t rcon[10] = {0x01u, 0x02u, 0x04u, 0x08u, 0x10u, 0x20u, 0x40u, 0x80u, 0x1Bu, 0x36u};
    uint8_t zero[16] = {0u};
    uint8_t l[16];
    unsigned i;
    for (i = 0u; i < 16u; i++) {
        k->rk[i] = key[i];
    }
    for (i = 16u; i < 176u; i += 4u) { /* FIPS 197 5.2 on bytes: w[i] = w[i-4] ^ f(w[i-1]) */
        uint8_t w[4];
        unsigned j;
        for (j = 0u; j < 4u; j++) {
            w[j] = k->rk[i - 4u + j];
        }
        if (i % 16u == 0u) {
            uint8_t w0 = w[0];
            w[0] = w[1];
            w[1] = w[2];
            w[2] = w[3];
            w[3] = w0;
            store32(w, sub_word(load32(w)));
            w[0] = (uint8_t)(w[0] ^ rcon[i / 16u - 1u]);
        }
        for (j = 0u; j < 4u; j++) {
            k->rk[i + j] = (uint8_t)(k->rk[i - 16u + j] ^ w[j]);
        }
    }
    busr_aes128_encrypt(k, zero, l); /* SP 800-38B 6.1: L = AES(K, 0), K1 = dbl(L), K2 = dbl(K1) */
    dbl(l, k->k1);
    dbl(k->k1, k->k2);
}

void busr_cmac(const busr_cmac_key_t *k, const uint8_t *msg, size_t n, uint8_t mac[16])
{
    uint8_t x[16] = {0u};
    uint8_t y[16];
    size_t blocks = n == 0u ? 1u : (n + 15u) / 16u;
    size_t b;
    unsigned i;
    for (b = 0u; b + 1u < blocks; b++) {
        for (i = 0u; i < 16u; i++) {
            y[i] = (uint8_t)(x[i] ^ msg[16u * b + i]);
        }
        busr_aes128_encrypt(k, y, x);
    }
    for (i = 0u; i < 16u; i++) { /* the last block: complete (^ K1) or padded 10..0 (^ K2) */
        size_t at = 16u * b + i;
        uint8_t m = at < n ? msg[at] : (uint8_t)(at == n ? 0x80u : 0u);
        uint8_t sub = (n != 0u && n % 16u == 0u) ? k->k1[i] : k->k2[i];
        y[i] = (uint8_t)(x[i] ^ m ^ sub);
    }
    busr_aes128_encrypt(k, y, mac);
}

int busr_mac_equal(const uint8_t *a, const uint8_t *b, size_t n)
{
    uint8_t diff = 0u;
    size_t i;
    for (i = 0u; i < n; i++) {
        diff = (uint8_t)(diff | (a[i] ^ b[i]));
    }
    return diff == 0u;
}

void busr_secoc_mac(const busr_cmac_key_t *k, uint32_t data_id, uint32_t nonce, uint32_t counter,
                    const uint8_t *payload, size_t n, uint8_t mac[BUSR_MAC_BYTES])
{
    uint8_t msg[10u + 3u * BUSR_DLC];
    uint8_t full[16];
    size_t i;
    if (n > 3u * BUSR_DLC) {
        n = 3u * BUSR_DLC; /* no payload of the protocol is longer (a status report: 3 frames) */
    }
    msg[0] = (uint8_t)(data_id & 0xFFu);
    msg[1] = (uint8_t)((data_id >> 8) & 0xFFu);
    store32(&msg[2], nonce);
    store32(&msg[6], counter);
    for (i = 0u; i < n; i++) {
        msg[10u + i] = payload[i];
    }
    busr_cmac(k, msg, 10u + n, full);
    for (i = 0u; i < BUSR_MAC_BYTES; i++) {
        mac[i] = full[i];
    }
}

void busr_auth_cmd_sign(const busr_cmac_key_t *k, uint8_t robot, uint32_t nonce, uint32_t fv,
                        const uint8_t thrust[BUSR_DLC], const uint8_t servo[BUSR_DLC], uint8_t data[BUSR_DLC])
{
    uint8_t pair[2u * BUSR_DLC];
    busr_auth_cmd_t m;
    unsigned i;
    for (i = 0u; i < BUSR_DLC; i++) {
        pair[i] = thrust[i];
        pair[BUSR_DLC + i] = servo[i];
    }
    m.fresh_hi = (fv >> 4) & 0xFu;
    m.mac = 0u;
    (void)busr_auth_cmd_encode(&m, robot, (uint8_t)(fv & 0xFu), data);
    busr_secoc_mac(k, busr_auth_cmd_can_id(robot), nonce, fv, pair, sizeof pair, &data[2]);
    data[0] = busr_e2e_crc(busr_auth_cmd_can_id(robot), data);
}
