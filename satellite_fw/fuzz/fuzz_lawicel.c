/*
 * libFuzzer target: the LAWICEL (slcan) parser: lawicel_rx_push on a byte stream cut into chunks,
 * lawicel_line_parse on one line, lawicel_frame_format into a buffer of exactly the given size.
 *
 * Input: byte 0 = chunk size - 1 for the stream, then the stream bytes (also parsed as one line);
 * the first 13 bytes also describe a frame for the format round trip.
 * Oracles (independent of lawicel.c: a reference splitter and grammar check written from
 * lawicel.h's description):
 *   - the items come in the order and of the kind the reference splitter predicts: one per '\r',
 *     an ERROR per '\a' (preceded by MALFORMED if a line was pending), a dropped overlong line
 *     is MALFORMED; a FRAME line is exactly one that the reference grammar accepts;
 *   - a FRAME item formats back to its line (hex digits upper-cased) and parses again to itself;
 *   - formatting never writes past cap and, when it succeeds, parses back to the same frame.
 */
#include <ctype.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_input.h"
#include "lawicel.h"
#include "tfr_err.h"

#define MAX_ITEMS 4096

struct ref_item {
    enum lawicel_item kind;
    char line[LAWICEL_MAX_LINE];
    size_t len;
};

struct check {
    struct ref_item *ref;
    int n_ref, next;
};

static bool is_hex(char c) { return isxdigit((unsigned char)c) != 0; }

static bool is_frame_kind(char c) { return c == 't' || c == 'T' || c == 'r' || c == 'R'; }

/* Reference grammar (lawicel.h): t/r + 3 hex id < 0x800, T/R + 8 hex id < 2^29, dlc '0'..'8',
 * then exactly 2 dlc hex digits for t/T and none for r/R. */
static bool ref_frame_line(const char *s, size_t n)
{
    if (n < 1 || !is_frame_kind(s[0])) return false;
    bool ext = s[0] == 'T' || s[0] == 'R', rtr = s[0] == 'r' || s[0] == 'R';
    size_t n_id = ext ? 8 : 3;
    if (n < n_id + 2) return false;
    char id[9] = {0};
    for (size_t i = 0; i < n_id; i++) {
        if (!is_hex(s[1 + i])) return false;
        id[i] = s[1 + i];
    }
    unsigned long v = strtoul(id, NULL, 16);
    if (v >= (ext ? 1ul << 29 : 1ul << 11)) return false;
    char d = s[1 + n_id];
    if (d < '0' || d > '8') return false;
    size_t want = rtr ? 0 : 2u * (size_t)(d - '0');
    if (n != n_id + 2 + want) return false;
    for (size_t i = 0; i < want; i++)
        if (!is_hex(s[n_id + 2 + i])) return false;
    return true;
}

static void ref_add(struct check *c, enum lawicel_item kind, const char *line, size_t len)
{
    if (c->n_ref >= MAX_ITEMS) return;
    struct ref_item *r = &c->ref[c->n_ref++];
    r->kind = kind;
    r->len = len;
    if (len) memcpy(r->line, line, len);
}

/* Reference splitter: terminators '\r' and '\a', lines over LAWICEL_MAX_LINE dropped, leading '\n' skipped. */
static void ref_split(struct check *c, const uint8_t *d, size_t n)
{
    char line[LAWICEL_MAX_LINE];
    size_t len = 0;
    bool over = false;
    for (size_t i = 0; i < n; i++) {
        char b = (char)d[i];
        if (b == '\a' || b == '\r') {
            if (over) {
                ref_add(c, LAWICEL_ITEM_MALFORMED, NULL, 0);
            } else if (b == '\a') {
                if (len) ref_add(c, LAWICEL_ITEM_MALFORMED, NULL, 0);
            } else {
                size_t s = 0;
                while (s < len && line[s] == '\n') s++;
                const char *l = line + s;
                size_t m = len - s;
                enum lawicel_item k = m == 0                                       ? LAWICEL_ITEM_OK
                                      : (m == 1 && (l[0] == 'z' || l[0] == 'Z'))   ? LAWICEL_ITEM_TX_ACK
                                      : !is_frame_kind(l[0])                       ? LAWICEL_ITEM_OTHER
                                      : ref_frame_line(l, m)                       ? LAWICEL_ITEM_FRAME
                                                                                   : LAWICEL_ITEM_MALFORMED;
                ref_add(c, k, l, m);
            }
            if (b == '\a') ref_add(c, LAWICEL_ITEM_ERROR, NULL, 0);
            len = 0;
            over = false;
        } else if (!over) {
            if (len >= LAWICEL_MAX_LINE) over = true;
            else line[len++] = b;
        }
    }
}

static bool same_frame(const struct tfr_can_frame *a, const struct tfr_can_frame *b)
{
    return a->id == b->id && a->dlc == b->dlc && a->ext == b->ext && a->rtr == b->rtr &&
           (a->rtr || memcmp(a->data, b->data, a->dlc) == 0);
}

static void on_item(void *ctx, enum lawicel_item kind, const struct tfr_can_frame *f)
{
    struct check *c = ctx;
    FUZZ_CHECK(c->next < c->n_ref);
    const struct ref_item *r = &c->ref[c->next++];
    FUZZ_CHECK(kind == r->kind);
    FUZZ_CHECK((kind == LAWICEL_ITEM_FRAME) == (f != NULL));
    if (kind != LAWICEL_ITEM_FRAME) return;
    char buf[LAWICEL_FRAME_MAX];
    int n = lawicel_frame_format(f, buf, sizeof buf);
    FUZZ_CHECK(n > 0 && (size_t)n == r->len + 1 && buf[n - 1] == '\r');
    for (size_t i = 0; i < r->len; i++) {
        char want = i == 0 ? r->line[0] : (char)toupper((unsigned char)r->line[i]);
        FUZZ_CHECK(buf[i] == want);
    }
    struct tfr_can_frame g;
    FUZZ_CHECK(lawicel_line_parse(buf, (size_t)n - 1, &g) == 0 && same_frame(f, &g));
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) return 0;
    size_t chunk = (size_t)data[0] + 1;
    const uint8_t *s = data + 1;
    size_t n = size - 1;

    /* the stream, in chunks, against the reference splitter */
    static struct ref_item ref[MAX_ITEMS];
    struct check c = {ref, 0, 0};
    ref_split(&c, s, n);
    if (c.n_ref < MAX_ITEMS) {
        struct lawicel_rx rx;
        lawicel_rx_init(&rx);
        for (size_t off = 0; off < n; off += chunk)
            lawicel_rx_push(&rx, s + off, n - off < chunk ? n - off : chunk, on_item, &c);
        FUZZ_CHECK(c.next == c.n_ref);
    }

    /* the whole stream as one line: accepted exactly when the reference grammar accepts it */
    struct tfr_can_frame f;
    int rc = lawicel_line_parse((const char *)s, n, &f);
    FUZZ_CHECK(rc == 0 || rc == -TFR_EPROTO);
    FUZZ_CHECK((rc == 0) == ref_frame_line((const char *)s, n));

    /* format a frame from the input into exactly cap bytes (ASan catches a write past cap) */
    struct fz in = {data, size};
    struct tfr_can_frame g = {0};
    g.id = fz_u32(&in);
    g.dlc = fz_u8(&in);
    uint8_t flags = fz_u8(&in);
    g.ext = flags & 1;
    g.rtr = flags & 2;
    if (flags & 4) g.id &= g.ext ? 0x1FFFFFFFu : 0x7FFu; /* mostly valid ids */
    if (flags & 8) g.dlc %= 9;
    fz_bytes(&in, g.data, 8);
    size_t cap = fz_u8(&in) % (LAWICEL_FRAME_MAX + 1);
    char *buf = malloc(cap ? cap : 1);
    int m = lawicel_frame_format(&g, buf, cap);
    bool valid = g.dlc <= 8 && g.id < (g.ext ? 1u << 29 : 1u << 11);
    size_t need = 1 + (g.ext ? 8u : 3u) + 1 + (g.rtr ? 0u : 2u * g.dlc) + 1;
    if (!valid) {
        FUZZ_CHECK(m == -TFR_EINVAL);
    } else if (cap < need) {
        FUZZ_CHECK(m == -TFR_ENOSPC);
    } else {
        FUZZ_CHECK(m == (int)need && buf[m - 1] == '\r');
        struct tfr_can_frame h;
        FUZZ_CHECK(lawicel_line_parse(buf, (size_t)m - 1, &h) == 0 && same_frame(&g, &h));
    }
    free(buf);
    return 0;
}
