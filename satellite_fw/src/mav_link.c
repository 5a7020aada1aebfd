/* MAVLink 2 with signing over the mavgen C library (mav_link.h). The only user of its channel state. */
#include "mav_link.h"

#include <math.h>
#include <string.h>

#define CHAN_RX MAVLINK_COMM_0
#define CHAN_TX MAVLINK_COMM_1

static mavlink_signing_t signing;
static mavlink_signing_streams_t streams;
/* The frame being received, as its bytes arrive (it may span calls in stream mode). */
static uint8_t cur[MAVLINK_MAX_PACKET_LEN];
static size_t cur_len;
/* Signing state before a refused (bad-CRC) signed frame's signature block, restored after it. */
static mavlink_signing_streams_t saved_streams;
static uint64_t saved_timestamp;
static bool restore;

static const char *const reject_names[MAV_REJ_N] = {"bad_magic", "mavlink1", "truncated", "bad_crc", "unknown_msgid",
                                                    "unsigned", "bad_signature", "replay", "stale_stream"};

const char *mav_reject_name(enum mav_reject r) { return r < MAV_REJ_N ? reject_names[r] : "?"; }

int mav_link_init(struct mav_link *l, const uint8_t *key, uint8_t link_id, uint8_t sysid, uint8_t compid)
{
    memset(l, 0, sizeof *l);
    l->sysid = sysid;
    l->compid = compid;
    memset(&signing, 0, sizeof signing);
    memset(&streams, 0, sizeof streams);
    cur_len = 0;
    restore = false;
    mavlink_reset_channel_status(CHAN_RX);
    mavlink_status_t *rx = mavlink_get_channel_status(CHAN_RX), *tx = mavlink_get_channel_status(CHAN_TX);
    if (key != NULL) {
        memcpy(signing.secret_key, key, sizeof signing.secret_key);
        signing.link_id = link_id;
        signing.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
        signing.accept_unsigned_callback = NULL; /* refuse every unsigned frame */
        signing.timestamp = 0;
        rx->signing = tx->signing = &signing;
        rx->signing_streams = tx->signing_streams = &streams;
        l->signing_on = true;
    } else {
        rx->signing = tx->signing = NULL;
        rx->signing_streams = tx->signing_streams = NULL;
    }
    return 0;
}

uint64_t mav_link_sim_timestamp(const struct mav_link *l, double t)
{
    if (!(t >= 0.0) || !isfinite(t)) t = 0.0;
    return l->epoch_offset + (uint64_t)floor(t * 1e5 + 1e-6);
}

static void reject(struct mav_link *l, enum mav_reject r, uint32_t msgid, mav_link_bad_fn bad, void *ctx)
{
    l->rejected[r]++;
    if (bad) bad(ctx, r, msgid);
}

/* Why mavlink_frame_char refused a frame (as protocol/ctest/mavlink_echo.c classifies). */
static enum mav_reject classify(const mavlink_message_t *rx, uint8_t framing)
{
    if (framing == MAVLINK_FRAMING_BAD_CRC) return mavlink_get_msg_entry(rx->msgid) == NULL ? MAV_REJ_UNKNOWN_MSGID
                                                                                            : MAV_REJ_BAD_CRC;
    if (!(rx->incompat_flags & MAVLINK_IFLAG_SIGNED))
        return rx->magic == MAVLINK_STX_MAVLINK1 ? MAV_REJ_MAVLINK1 : MAV_REJ_UNSIGNED;
    if (signing.last_status == MAVLINK_SIGNING_STATUS_REPLAY) return MAV_REJ_REPLAY;
    if (signing.last_status == MAVLINK_SIGNING_STATUS_OLD_TIMESTAMP) return MAV_REJ_STALE_STREAM;
    return MAV_REJ_BAD_SIGNATURE;
}

void mav_link_parse(struct mav_link *l, const uint8_t *data, size_t len, mav_link_rx_fn rx, mav_link_bad_fn bad,
                    void *ctx)
{
    mavlink_status_t *st = mavlink_get_channel_status(CHAN_RX);
    mavlink_message_t *rxbuf = mavlink_get_channel_buffer(CHAN_RX);
    bool in_garbage = false;
    for (size_t i = 0; i < len; i++) {
        if (st->parse_state == MAVLINK_PARSE_STATE_IDLE || st->parse_state == MAVLINK_PARSE_STATE_UNINIT) {
            bool start = data[i] == MAVLINK_STX || data[i] == MAVLINK_STX_MAVLINK1;
            if (!start && !in_garbage) reject(l, MAV_REJ_BAD_MAGIC, 0, bad, ctx);
            in_garbage = !start;
            cur_len = 0;
        }
        if (cur_len < sizeof cur) cur[cur_len++] = data[i];
        mavlink_message_t msg;
        mavlink_status_t rstat;
        uint8_t r = mavlink_frame_char(CHAN_RX, data[i], &msg, &rstat);
        if (r == MAVLINK_FRAMING_OK) {
            if (msg.magic == MAVLINK_STX_MAVLINK1) {
                reject(l, MAV_REJ_MAVLINK1, msg.msgid, bad, ctx);
            } else {
                l->accepted++;
                /* the bytes as received (a re-encoded copy would trim trailing zero payload bytes
                 * and no longer match its CRC and signature) */
                if (rx) rx(ctx, &msg, cur, cur_len);
            }
        } else if (r == MAVLINK_FRAMING_BAD_CRC || r == MAVLINK_FRAMING_BAD_SIGNATURE) {
            /* A signed frame with a bad CRC (or an unknown id) is reported at its CRC, before its
             * 13-byte signature block, and once more after it: count it there (one verdict per frame,
             * the signature not rescanned as garbage; cut off inside it, it is truncated, as
             * protocol.mavlink.FrameParser). */
            if (st->parse_state == MAVLINK_PARSE_STATE_SIGNATURE_WAIT_BAD_CRC) {
                /* the library checks that signature anyway and, if it verifies, records its stream and
                 * timestamp: a refused frame must not move the replay state, so restore it after */
                saved_streams = streams;
                saved_timestamp = signing.timestamp;
                restore = true;
                continue;
            }
            if (restore) {
                streams = saved_streams;
                signing.timestamp = saved_timestamp;
                restore = false;
            }
            reject(l, classify(rxbuf, r), rxbuf->msgid, bad, ctx);
            st->msg_received = MAVLINK_FRAMING_INCOMPLETE;
            st->parse_state = MAVLINK_PARSE_STATE_IDLE;
        }
    }
    if (!l->stream && st->parse_state != MAVLINK_PARSE_STATE_IDLE && st->parse_state != MAVLINK_PARSE_STATE_UNINIT) {
        reject(l, MAV_REJ_TRUNCATED, 0, bad, ctx);
        mavlink_reset_channel_status(CHAN_RX);
        if (restore) { /* a refused frame cut inside its signature block */
            streams = saved_streams;
            signing.timestamp = saved_timestamp;
            restore = false;
        }
    }
}

void mav_link_key_from_passphrase(const char *pass, size_t len, uint8_t key[32])
{
    mavlink_sha256_ctx ctx;
    uint8_t first6[6];
    mavlink_sha256_init(&ctx);
    mavlink_sha256_update(&ctx, pass, (uint32_t)len);
    mavlink_sha256_final_48(&ctx, first6); /* pads and runs the last block: ctx.counter holds H0..H7 */
    for (int i = 0; i < 8; i++)
        for (int b = 0; b < 4; b++) key[4 * i + b] = (uint8_t)(ctx.counter[i] >> (24 - 8 * b));
}

/* Signing clock: max(sim time, the library's running timestamp: last sent + 1, newest accepted). */
static void stamp(struct mav_link *l, double t)
{
    uint64_t ts = mav_link_sim_timestamp(l, t);
    if (ts > signing.timestamp) signing.timestamp = ts;
}

static size_t finish(struct mav_link *l, mavlink_message_t *m, uint8_t *buf)
{
    l->sent++;
    return mavlink_msg_to_send_buffer(buf, m);
}

#define MAV_LINK_ENCODER(fname, type, lower)                                         \
    size_t fname(struct mav_link *l, const type *s, double t, uint8_t *buf)          \
    {                                                                                \
        mavlink_message_t m;                                                         \
        stamp(l, t);                                                                 \
        mavlink_msg_##lower##_encode_chan(l->sysid, l->compid, CHAN_TX, &m, s);      \
        return finish(l, &m, buf);                                                   \
    }

MAV_LINK_ENCODER(mav_link_encode_ack, mavlink_tfr_schedule_ack_t, tfr_schedule_ack)
MAV_LINK_ENCODER(mav_link_encode_command_ack, mavlink_tfr_command_ack_t, tfr_command_ack)
MAV_LINK_ENCODER(mav_link_encode_request, mavlink_tfr_schedule_request_t, tfr_schedule_request)
MAV_LINK_ENCODER(mav_link_encode_estimate, mavlink_tfr_state_estimate_t, tfr_state_estimate)
MAV_LINK_ENCODER(mav_link_encode_health, mavlink_tfr_thruster_health_t, tfr_thruster_health)
MAV_LINK_ENCODER(mav_link_encode_heartbeat, mavlink_heartbeat_t, heartbeat)
MAV_LINK_ENCODER(mav_link_encode_schedule, mavlink_tfr_schedule_t, tfr_schedule)
