/*
 * libFuzzer target: the MAVLink 2 frame parser with signature check (mav_link_parse, signing on).
 *
 * Input: a configuration byte (bit 0: stream mode, l->stream, as over a serial line: each datagram
 * is handed over in two reads cut at (cfg >> 1) / 128 of its length, and frames may span
 * datagrams), then a sequence of records, each adding to the current datagram; a record with bit 7
 * of its head byte (or the end of the input) hands the datagram to mav_link_parse.
 *   head & 3 == 0   raw: len = next byte, then len bytes as they are (e.g. real frames signed by
 *                   the Python side, see gen_seeds.py);
 *   head & 3 == 1   a frame the harness builds and signs with FUZZ_KEY, 2 unsigned, 3 signed with
 *                   another key; fields: message selector, sysid, compid, link id, timestamp step,
 *                   payload length and bytes; head & 4: a one-byte corruption after the header.
 * Oracles:
 *   - every frame handed to the rx callback is signed, its CRC and its signature verify under
 *     FUZZ_KEY, its bytes are a slice of what arrived (the datagram; in stream mode the stream: what
 *     goes into the .tlog is what came in), and its stream's timestamp is newer than the last
 *     accepted one of that stream;
 *   - for a datagram made of built frames only (stream mode: in a stream of such datagrams only):
 *     exactly one verdict per frame, and the verdict the MAVLink 2 signing rules give (reference
 *     model below: CRC, unsigned, key, replay per (sysid, compid, link) stream, stale new stream
 *     > 60 s behind, at most 16 streams).
 */
#define _GNU_SOURCE /* memmem */
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "fuzz_input.h"
#include "keyfile.h"
#include "mav_link.h"

/* Fuzz-only key (not a secret: it signs the seed corpus; gen_seeds.py reads it from here). */
#define FUZZ_KEY_HEX "a0a1a2a3a4a5a6a7a8a9aaabacadaeafb0b1b2b3b4b5b6b7b8b9babbbcbdbebf"

#define MAX_DGRAM 2048
#define MAX_STREAM 8192
#define MAX_FRAMES 64
#define STALE_UNITS 6000000ull /* 60 s [10 us], MAVLINK_SIGNING_TIMESTAMP_LIMIT */

static uint8_t key[32], other_key[32];
static const mavlink_msg_entry_t msg_table[] = MAVLINK_MESSAGE_CRCS;
static const uint32_t tfr_ids[] = {MAVLINK_MSG_ID_TFR_SCHEDULE, MAVLINK_MSG_ID_TFR_SCHEDULE_ACK,
                                   MAVLINK_MSG_ID_TFR_SCHEDULE_REQUEST, MAVLINK_MSG_ID_TFR_STATE_ESTIMATE,
                                   MAVLINK_MSG_ID_TFR_THRUSTER_HEALTH, MAVLINK_MSG_ID_HEARTBEAT};

struct stream {
    uint8_t sysid, compid, link;
    uint64_t ts;
};

/* What the receiver's signing state should be (the reference model) and what the parser did. */
struct model {
    struct stream st[16];
    int n_st;
    uint64_t sig_ts;          /* receiver's signing timestamp: max accepted */
    struct stream acc[16];    /* streams as seen by the rx oracle */
    int n_acc;
    uint64_t acc_max_ts;
    uint32_t n_ok, n_bad;     /* callbacks over the whole input */
    const uint8_t *dgram;     /* what the logged frames must be a slice of */
    size_t dgram_len;
    bool stream;
    uint8_t cut;              /* stream mode: cut point of each datagram [1/128] */
    uint8_t hist[MAX_STREAM]; /* stream mode: the bytes so far */
    size_t hist_len;
    bool stream_clean;        /* stream mode: every datagram so far was built frames only */
    int verdicts;             /* in the current parse */
    int n_exp;
    int expect[MAX_FRAMES];   /* -1 accepted, else enum mav_reject */
    int got[MAX_FRAMES];
};

static void init_keys(void)
{
    static bool done;
    if (done) return;
    FUZZ_CHECK(keyfile_parse_hex(FUZZ_KEY_HEX, strlen(FUZZ_KEY_HEX), key) == 0);
    for (int i = 0; i < 32; i++) other_key[i] = (uint8_t)(key[i] ^ 0x5a);
    done = true;
}

/* The dialect's entry of a message id (this file's copy of the library's sorted table), or NULL. */
static const mavlink_msg_entry_t *entry_of(uint32_t id) { return mavlink_get_msg_entry(id); }

/* Signature of frame[0..len-6) under k (6 bytes, SHA-256 truncated, MAVLink 2 signing). */
static void signature_of(const uint8_t *k, const uint8_t *frame, size_t len, uint8_t out[6])
{
    mavlink_sha256_ctx ctx;
    mavlink_sha256_init(&ctx);
    mavlink_sha256_update(&ctx, k, 32);
    mavlink_sha256_update(&ctx, frame, (uint32_t)(len - 6));
    mavlink_sha256_final_48(&ctx, out);
}

static uint64_t ts48(const uint8_t *p)
{
    uint64_t t = 0;
    for (int i = 5; i >= 0; i--) t = t << 8 | p[i];
    return t;
}

static void on_rx(void *ctx, const mavlink_message_t *msg, const uint8_t *frame, size_t len)
{
    struct model *m = ctx;
    FUZZ_CHECK(len >= 10 + 2 + 13 && len <= MAVLINK_MAX_PACKET_LEN);
    FUZZ_CHECK(frame[0] == MAVLINK_STX && (frame[2] & MAVLINK_IFLAG_SIGNED));
    size_t plen = frame[1];
    FUZZ_CHECK(len == 10 + plen + 2 + 13);
    /* the bytes logged are a slice of what arrived */
    FUZZ_CHECK(memmem(m->dgram, m->dgram_len, frame, len) != NULL);
    const mavlink_msg_entry_t *e = entry_of(msg->msgid);
    FUZZ_CHECK(e != NULL);
    uint16_t crc = crc_calculate(frame + 1, (uint16_t)(9 + plen));
    crc_accumulate(e->crc_extra, &crc);
    FUZZ_CHECK(frame[10 + plen] == (crc & 0xFF) && frame[11 + plen] == (crc >> 8));
    uint8_t sig[6];
    signature_of(key, frame, len, sig);
    FUZZ_CHECK(memcmp(sig, frame + len - 6, 6) == 0);
    /* replay protection: per stream, timestamps strictly increase */
    const uint8_t *blk = frame + len - 13;
    uint64_t ts = ts48(blk + 1);
    int i = 0;
    while (i < m->n_acc && !(m->acc[i].sysid == frame[5] && m->acc[i].compid == frame[6] && m->acc[i].link == blk[0]))
        i++;
    if (i < m->n_acc) {
        FUZZ_CHECK(ts > m->acc[i].ts);
    } else {
        FUZZ_CHECK(m->n_acc < 16);
        m->acc[m->n_acc++] = (struct stream){frame[5], frame[6], blk[0], 0};
    }
    m->acc[i].ts = ts;
    if (ts > m->acc_max_ts) m->acc_max_ts = ts;
    m->n_ok++;
    if (m->verdicts < MAX_FRAMES) m->got[m->verdicts] = -1;
    m->verdicts++;
}

static void on_bad(void *ctx, enum mav_reject r, uint32_t msgid)
{
    (void)msgid;
    struct model *m = ctx;
    FUZZ_CHECK(r < MAV_REJ_N);
    m->n_bad++;
    if (m->verdicts < MAX_FRAMES) m->got[m->verdicts] = (int)r;
    m->verdicts++;
}

/* Expected verdict of a well-formed signed frame with a good CRC under FUZZ_KEY (updates the model). */
static int model_signed(struct model *m, uint8_t sysid, uint8_t compid, uint8_t link, uint64_t ts)
{
    int i = 0;
    while (i < m->n_st && !(m->st[i].sysid == sysid && m->st[i].compid == compid && m->st[i].link == link)) i++;
    if (i == m->n_st) {
        if (m->n_st == 16) return MAV_REJ_BAD_SIGNATURE; /* too many streams */
        if (ts + STALE_UNITS < m->sig_ts) return MAV_REJ_STALE_STREAM;
        m->st[m->n_st++] = (struct stream){sysid, compid, link, ts};
    } else {
        if (ts <= m->st[i].ts) return MAV_REJ_REPLAY;
        m->st[i].ts = ts;
    }
    if (ts > m->sig_ts) m->sig_ts = ts;
    return -1;
}

/* Build one frame from the input into buf; returns its length and sets *expect. */
static size_t build_frame(struct fz *in, uint8_t head, struct model *m, uint64_t *ts_last, uint8_t *buf,
                          int *expect)
{
    int kind = head & 3; /* 1 signed, 2 unsigned, 3 other key */
    uint8_t sel = fz_u8(in);
    uint32_t msgid;
    if (sel & 0x80) {
        msgid = tfr_ids[(sel & 0x7f) % (sizeof tfr_ids / sizeof tfr_ids[0])];
    } else if (sel == 0x7f) {
        msgid = 0xABCDE; /* not in the dialect */
    } else {
        msgid = msg_table[sel % (sizeof msg_table / sizeof msg_table[0])].msgid;
    }
    const mavlink_msg_entry_t *e = entry_of(msgid);
    uint8_t sysid = fz_u8(in), compid = fz_u8(in), link = fz_u8(in) & 3;
    int16_t step = (int16_t)fz_u16(in);
    int64_t ts = (int64_t)*ts_last + (head & 0x10 ? (int64_t)step * 1000 : step);
    if (ts < 0) ts = 0;
    *ts_last = (uint64_t)ts;
    uint8_t lsel = fz_u8(in);
    size_t maxlen = e ? e->max_msg_len : 255;
    size_t plen = head & 0x20 ? maxlen : lsel % (maxlen + 1); /* within the message's largest payload */
    bool signed_ = kind != 2;
    buf[0] = MAVLINK_STX;
    buf[1] = (uint8_t)plen;
    buf[2] = signed_ ? MAVLINK_IFLAG_SIGNED : 0;
    buf[3] = 0;
    buf[4] = fz_u8(in); /* seq */
    buf[5] = sysid;
    buf[6] = compid;
    buf[7] = (uint8_t)(msgid & 0xFF);
    buf[8] = (uint8_t)(msgid >> 8);
    buf[9] = (uint8_t)(msgid >> 16);
    fz_bytes(in, buf + 10, plen);
    uint16_t crc = crc_calculate(buf + 1, (uint16_t)(9 + plen));
    crc_accumulate(e ? e->crc_extra : 0, &crc);
    buf[10 + plen] = (uint8_t)(crc & 0xFF);
    buf[11 + plen] = (uint8_t)(crc >> 8);
    size_t len = 12 + plen;
    if (signed_) {
        mavlink_signing_t s = {.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING, .link_id = link, .timestamp = (uint64_t)ts};
        memcpy(s.secret_key, kind == 3 ? other_key : key, 32);
        len += mavlink_sign_packet(&s, buf + len, buf, 10, buf + 10, (uint8_t)plen, buf + 10 + plen);
    }
    bool corrupt = head & 4;
    if (corrupt) { /* one byte after the header: payload, CRC or signature (framing unchanged) */
        uint8_t pos = fz_u8(in), x = fz_u8(in) | 1;
        buf[10 + pos % (len - 10)] ^= x;
        corrupt = pos % (len - 10) < plen + 2; /* payload/CRC (else a signature byte) */
    }
    if (e == NULL) {
        *expect = MAV_REJ_UNKNOWN_MSGID;
    } else if (corrupt) {
        *expect = MAV_REJ_BAD_CRC; /* CRC-16 detects every single-byte error */
    } else if (!signed_) {
        *expect = MAV_REJ_UNSIGNED;
    } else if (kind == 3 || (head & 4)) {
        *expect = MAV_REJ_BAD_SIGNATURE;
    } else {
        *expect = model_signed(m, sysid, compid, link, (uint64_t)ts);
    }
    return len;
}

static void parse_dgram(struct mav_link *l, struct model *m, const uint8_t *d, size_t n, bool built_only)
{
    m->dgram = d;
    m->dgram_len = n;
    m->verdicts = 0;
    if (m->stream) {
        if (m->hist_len + n > MAX_STREAM) { /* keep the tail: a frame spans at most 280 bytes */
            size_t keep = m->hist_len < 512 ? m->hist_len : 512;
            memmove(m->hist, m->hist + m->hist_len - keep, keep);
            m->hist_len = keep;
        }
        memcpy(m->hist + m->hist_len, d, n);
        m->hist_len += n;
        m->dgram = m->hist;
        m->dgram_len = m->hist_len;
        m->stream_clean = m->stream_clean && built_only;
        built_only = m->stream_clean;
        size_t cut = n * m->cut / 128;
        mav_link_parse(l, d, cut, on_rx, on_bad, m);
        mav_link_parse(l, d + cut, n - cut, on_rx, on_bad, m);
    } else {
        mav_link_parse(l, d, n, on_rx, on_bad, m);
    }
    if (built_only) {
        if (m->verdicts != m->n_exp || memcmp(m->got, m->expect, (size_t)m->n_exp * sizeof m->got[0]) != 0) {
            fprintf(stderr, "datagram of %d built frames (%zu bytes): expected", m->n_exp, n);
            for (int i = 0; i < m->n_exp; i++) fprintf(stderr, " %s", m->expect[i] < 0 ? "ok" : mav_reject_name(m->expect[i]));
            fprintf(stderr, "; got %d:", m->verdicts);
            for (int i = 0; i < m->verdicts && i < MAX_FRAMES; i++)
                fprintf(stderr, " %s", m->got[i] < 0 ? "ok" : mav_reject_name(m->got[i]));
            fputc('\n', stderr);
        }
        FUZZ_CHECK(m->verdicts == m->n_exp); /* one verdict per frame */
        for (int i = 0; i < m->n_exp; i++) FUZZ_CHECK(m->got[i] == m->expect[i]);
    }
    m->n_exp = 0;
    /* the library's signing state follows from the accepted frames alone: resynchronise the model */
    memcpy(m->st, m->acc, sizeof m->st);
    m->n_st = m->n_acc;
    m->sig_ts = m->acc_max_ts;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    init_keys();
    static struct model m;
    memset(&m, 0, sizeof m);
    struct mav_link l;
    mav_link_init(&l, key, 1, 1, 1);
    struct fz in = {data, size};
    uint8_t cfg = fz_u8(&in);
    l.stream = m.stream = cfg & 1;
    m.cut = cfg >> 1;
    m.stream_clean = true;
    uint8_t dgram[MAX_DGRAM];
    size_t n = 0;
    bool built_only = true;
    uint64_t ts_last = 10000000; /* 100 s */
    while (!fz_empty(&in)) {
        uint8_t head = fz_u8(&in);
        if ((head & 3) == 0) {
            size_t k = fz_u8(&in);
            if (n + k > MAX_DGRAM) k = MAX_DGRAM - n;
            fz_bytes(&in, dgram + n, k);
            n += k;
            built_only = false;
        } else if (n + MAVLINK_MAX_PACKET_LEN <= MAX_DGRAM && m.n_exp < MAX_FRAMES) {
            n += build_frame(&in, head, &m, &ts_last, dgram + n, &m.expect[m.n_exp]);
            m.n_exp++;
        } else {
            head |= 0x80;
        }
        if (head & 0x80 || fz_empty(&in)) {
            parse_dgram(&l, &m, dgram, n, built_only);
            n = 0;
            built_only = true;
        }
    }
    uint32_t rejected = 0;
    for (int r = 0; r < MAV_REJ_N; r++) rejected += l.rejected[r];
    FUZZ_CHECK(l.accepted == m.n_ok && rejected == m.n_bad); /* every verdict counted once */
    return 0;
}
