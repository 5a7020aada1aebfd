/*
 * MAVLink with signing: signed round trip, unsigned / bad signature / replay refused, random bytes, timestamps;
 * regressions found by fuzz/fuzz_mav_link.c: one verdict for a signed frame with a bad CRC, the logged frame is
 * the received bytes, a refused frame leaves the replay state alone (a first version of the bad-CRC fix did not),
 * also when frames span reads of a byte stream.
 */
#include <stdlib.h>

#include "fakes.h"
#include "keyfile.h"
#include "mav_link.h"

static const uint8_t KEY_A[32] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16,
                                  17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32};
static const uint8_t KEY_B[32] = {9};

struct rx {
    int ok, bad[MAV_REJ_N];
    uint32_t last_bad_msgid;
    mavlink_tfr_schedule_t sched;
    uint8_t frame[MAVLINK_MAX_PACKET_LEN];
    size_t frame_len;
};

static void on_rx(void *ctx, const mavlink_message_t *m, const uint8_t *frame, size_t len)
{
    struct rx *r = ctx;
    assert_true(len <= sizeof r->frame);
    memcpy(r->frame, frame, len);
    r->frame_len = len;
    r->ok++;
    if (m->msgid == MAVLINK_MSG_ID_TFR_SCHEDULE) mavlink_msg_tfr_schedule_decode(m, &r->sched);
}

static void on_bad(void *ctx, enum mav_reject why, uint32_t msgid)
{
    struct rx *r = ctx;
    r->bad[why]++;
    r->last_bad_msgid = msgid;
}

static size_t schedule_frame(const uint8_t *key, double t, uint8_t *buf)
{
    struct mav_link g; /* the "ground": same library instance, re-initialised */
    mav_link_init(&g, key, 0, 255, 190);
    float u[3] = {0.01f, 0, 0};
    mavlink_tfr_schedule_t p[1];
    fake_ground_schedule(42, 10, 8, 1, 1, 3, TFR_CONTROL_LAYOUT_PAIRS, 2, u, p);
    return mav_link_encode_schedule(&g, &p[0], t, buf);
}

/*
 * A signed MAVLink 2 frame built by hand (not trimmed as the encoders do): header, payload[plen], CRC over
 * bytes 1.. + crc_extra, then the 13-byte signature block (link id, 48-bit timestamp, SHA-256 truncated).
 */
static size_t signed_frame(const uint8_t *key, uint32_t msgid, uint8_t crc_extra, const uint8_t *payload,
                           uint8_t plen, uint8_t link_id, uint64_t ts, uint8_t *buf)
{
    uint8_t hdr[10] = {MAVLINK_STX, plen, MAVLINK_IFLAG_SIGNED, 0, 0, 255, 190,
                       (uint8_t)msgid, (uint8_t)(msgid >> 8), (uint8_t)(msgid >> 16)};
    memcpy(buf, hdr, sizeof hdr);
    memcpy(buf + 10, payload, plen);
    uint16_t crc = crc_calculate(buf + 1, (uint16_t)(9 + plen));
    crc_accumulate(crc_extra, &crc);
    buf[10 + plen] = (uint8_t)(crc & 0xFF);
    buf[11 + plen] = (uint8_t)(crc >> 8);
    mavlink_signing_t s = {.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING, .link_id = link_id, .timestamp = ts};
    memcpy(s.secret_key, key, 32);
    return 12u + plen + mavlink_sign_packet(&s, buf + 12 + plen, buf, 10, buf + 10, plen, buf + 10 + plen);
}

static void test_signed_bad_crc_is_one_verdict(void **state)
{
    (void)state;
    uint8_t d[2 * MAVLINK_MAX_PACKET_LEN];
    size_t n1 = schedule_frame(KEY_A, 2.0, d);
    size_t n2 = schedule_frame(KEY_A, 3.0, d + n1);
    d[12] ^= 0x40; /* a payload byte of the first frame: its CRC fails */
    struct mav_link sat;
    mav_link_init(&sat, KEY_A, 1, 1, 1);
    struct rx r = {0};
    mav_link_parse(&sat, d, n1 + n2, on_rx, on_bad, &r);
    /* was: bad_crc, then the signature block rescanned as garbage (bad_magic, possibly more) */
    assert_int_equal(r.bad[MAV_REJ_BAD_CRC], 1);
    assert_int_equal(r.bad[MAV_REJ_BAD_MAGIC], 0);
    assert_int_equal(r.bad[MAV_REJ_TRUNCATED], 0);
    assert_int_equal(r.ok, 1);
    assert_int_equal(sat.rejected[MAV_REJ_BAD_CRC] + sat.rejected[MAV_REJ_BAD_MAGIC], 1);
    /* cut inside its signature block: truncated (as protocol.mavlink.FrameParser), not a bad CRC */
    struct rx r2 = {0};
    mav_link_parse(&sat, d, n1 - 4, on_rx, on_bad, &r2);
    assert_int_equal(r2.bad[MAV_REJ_TRUNCATED], 1);
    assert_int_equal(r2.bad[MAV_REJ_BAD_CRC], 0);
}

static void test_rx_frame_is_the_received_bytes(void **state)
{
    (void)state;
    /* HEARTBEAT payload (9 bytes) whose last bytes are zero: MAVLink 2 allows sending them untrimmed */
    uint8_t payload[MAVLINK_MSG_ID_HEARTBEAT_LEN] = {7, 0, 0, 0, 1, 8, 0, 0, 0};
    uint8_t f[MAVLINK_MAX_PACKET_LEN];
    size_t n = signed_frame(KEY_A, MAVLINK_MSG_ID_HEARTBEAT, MAVLINK_MSG_ID_HEARTBEAT_CRC, payload, sizeof payload, 0,
                            100000, f);
    struct mav_link sat;
    mav_link_init(&sat, KEY_A, 1, 1, 1);
    struct rx r = {0};
    mav_link_parse(&sat, f, n, on_rx, on_bad, &r);
    assert_int_equal(r.ok, 1);
    /* was: a re-encoded copy, trimmed to 5 payload bytes, whose CRC and signature no longer verify */
    assert_int_equal(r.frame_len, n);
    assert_memory_equal(r.frame, f, n);
}

static void test_refused_signed_frame_leaves_replay_state(void **state)
{
    (void)state;
    uint8_t d[2 * MAVLINK_MAX_PACKET_LEN];
    uint8_t payload[4] = {1, 2, 3, 4};
    /* correctly signed, same stream (sysid 255, compid 190, link 0) as the schedule, newer timestamp,
     * but of a message id the dialect does not have */
    size_t n1 = signed_frame(KEY_A, 0xABCDE, 0, payload, sizeof payload, 0, 500000, d);
    size_t n2 = schedule_frame(KEY_A, 2.0, d + n1); /* timestamp 200000 */
    struct mav_link sat;
    mav_link_init(&sat, KEY_A, 1, 1, 1);
    struct rx r = {0};
    mav_link_parse(&sat, d, n1, on_rx, on_bad, &r);
    assert_int_equal(r.bad[MAV_REJ_UNKNOWN_MSGID], 1);
    mav_link_parse(&sat, d + n1, n2, on_rx, on_bad, &r);
    /* the library checks the signature of a frame it refuses for its CRC or id and records its stream
     * timestamp: with the bad-CRC fix reading the signature block, that made this schedule a replay */
    assert_int_equal(r.bad[MAV_REJ_REPLAY], 0);
    assert_int_equal(r.ok, 1);
    assert_int_equal(r.sched.schedule_id, 42);
}

static void test_stream_frames_split_across_reads(void **state)
{
    (void)state;
    uint8_t d[3 * MAVLINK_MAX_PACKET_LEN];
    uint8_t payload[4] = {1, 2, 3, 4};
    size_t n1 = signed_frame(KEY_A, 0xABCDE, 0, payload, sizeof payload, 0, 500000, d); /* refused, newer ts */
    size_t n2 = schedule_frame(KEY_A, 2.0, d + n1);                                      /* ts 200000 */
    struct mav_link sat;
    mav_link_init(&sat, KEY_A, 1, 1, 1);
    sat.stream = true; /* a serial byte stream: reads end anywhere */
    struct rx r = {0};
    size_t cut1 = n1 - 5, cut2 = n1 + n2 / 2; /* inside the refused frame's signature, inside the schedule */
    mav_link_parse(&sat, d, cut1, on_rx, on_bad, &r);
    mav_link_parse(&sat, d + cut1, cut2 - cut1, on_rx, on_bad, &r);
    mav_link_parse(&sat, d + cut2, n1 + n2 - cut2, on_rx, on_bad, &r);
    assert_int_equal(r.bad[MAV_REJ_UNKNOWN_MSGID], 1);
    assert_int_equal(r.bad[MAV_REJ_REPLAY] + r.bad[MAV_REJ_TRUNCATED] + r.bad[MAV_REJ_BAD_MAGIC], 0);
    assert_int_equal(r.ok, 1);
    /* was: the tail of the frame only (its bytes in the last read), and the refused frame's timestamp kept */
    assert_int_equal(r.frame_len, n2);
    assert_memory_equal(r.frame, d + n1, n2);
}

static void test_signed_roundtrip_and_replay(void **state)
{
    (void)state;
    uint8_t f[MAVLINK_MAX_PACKET_LEN];
    size_t n = schedule_frame(KEY_A, 2.0, f);
    assert_true(f[2] & MAVLINK_IFLAG_SIGNED);
    struct mav_link sat;
    mav_link_init(&sat, KEY_A, 1, 1, 1);
    struct rx r = {0};
    mav_link_parse(&sat, f, n, on_rx, on_bad, &r);
    assert_int_equal(r.ok, 1);
    assert_int_equal(r.sched.schedule_id, 42);
    assert_int_equal(r.sched.k_start, 10);
    mav_link_parse(&sat, f, n, on_rx, on_bad, &r); /* same frame again: replay */
    assert_int_equal(r.bad[MAV_REJ_REPLAY], 1);
    assert_int_equal(r.last_bad_msgid, MAVLINK_MSG_ID_TFR_SCHEDULE);
}

static void test_unsigned_and_bad_signature_refused(void **state)
{
    (void)state;
    uint8_t f[MAVLINK_MAX_PACKET_LEN];
    size_t n = schedule_frame(NULL, 2.0, f);
    struct mav_link sat;
    mav_link_init(&sat, KEY_A, 1, 1, 1);
    struct rx r = {0};
    mav_link_parse(&sat, f, n, on_rx, on_bad, &r);
    assert_int_equal(r.ok, 0);
    assert_int_equal(r.bad[MAV_REJ_UNSIGNED], 1);
    assert_int_equal(r.last_bad_msgid, MAVLINK_MSG_ID_TFR_SCHEDULE);
    n = schedule_frame(KEY_B, 2.0, f);
    mav_link_init(&sat, KEY_A, 1, 1, 1);
    mav_link_parse(&sat, f, n, on_rx, on_bad, &r);
    assert_int_equal(r.bad[MAV_REJ_BAD_SIGNATURE], 1);
    assert_string_equal(mav_reject_name(MAV_REJ_UNSIGNED), "unsigned");
}

static void test_random_bytes_and_truncation(void **state)
{
    (void)state;
    struct mav_link sat;
    mav_link_init(&sat, KEY_A, 1, 1, 1);
    struct rx r = {0};
    srand(2);
    uint8_t junk[300];
    for (int i = 0; i < 2000; i++) {
        size_t n = (size_t)(rand() % (int)sizeof junk);
        for (size_t j = 0; j < n; j++) junk[j] = (uint8_t)rand();
        if (n > 0 && i % 3 == 0) junk[0] = 0xFD;
        mav_link_parse(&sat, junk, n, on_rx, on_bad, &r);
    }
    assert_int_equal(r.ok, 0);
    uint8_t f[MAVLINK_MAX_PACKET_LEN];
    size_t n = schedule_frame(KEY_A, 3.0, f);
    mav_link_init(&sat, KEY_A, 1, 1, 1);
    mav_link_parse(&sat, f, n - 4, on_rx, on_bad, &r);
    assert_int_equal(r.bad[MAV_REJ_TRUNCATED] >= 1, 1);
    mav_link_parse(&sat, f, n, on_rx, on_bad, &r); /* the parser resynchronised */
    assert_int_equal(r.ok, 1);
}

static void test_sim_time_stamps_and_key_file_text(void **state)
{
    (void)state;
    struct mav_link l;
    mav_link_init(&l, KEY_A, 1, 1, 1);
    assert_int_equal(mav_link_sim_timestamp(&l, 0.0), 0);
    assert_int_equal(mav_link_sim_timestamp(&l, 1.5), 150000);   /* 10 us units */
    assert_int_equal(mav_link_sim_timestamp(&l, 0.000019), 1);
    uint8_t key[32];
    const char *hex = "0102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f20\n";
    assert_int_equal(keyfile_parse_hex(hex, strlen(hex), key), 0);
    assert_memory_equal(key, KEY_A, 32);
    assert_int_equal(keyfile_parse_hex("abcd", 4, key), -TFR_EINVAL);
    assert_int_equal(keyfile_parse_hex("zz02030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f20", 64, key),
                     -TFR_EINVAL);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_signed_roundtrip_and_replay),
        cmocka_unit_test(test_unsigned_and_bad_signature_refused),
        cmocka_unit_test(test_random_bytes_and_truncation),
        cmocka_unit_test(test_sim_time_stamps_and_key_file_text),
        cmocka_unit_test(test_signed_bad_crc_is_one_verdict),
        cmocka_unit_test(test_rx_frame_is_the_received_bytes),
        cmocka_unit_test(test_refused_signed_frame_leaves_replay_state),
        cmocka_unit_test(test_stream_frames_split_across_reads),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
