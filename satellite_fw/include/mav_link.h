/**
 * @file mav_link.h
 * @brief MAVLink 2 of the satellite over the mavgen C library, signing ON.
 *
 * All mavgen channel state lives in mav_link.c (the library's helpers keep static per-file
 * storage, so nothing else may call its channel functions). Channel 0 receives, channel 1 sends;
 * both use one mavlink_signing_t (flags SIGN_OUTGOING, accept_unsigned_callback = NULL: every
 * unsigned frame is refused) and one mavlink_signing_streams_t.
 * Signing timestamps are SIM time: ts = epoch_offset + floor(t_sim / 10 us), raised to the
 * library's running timestamp (max of sent + 1 and every accepted one), exactly as
 * protocol/mavlink.py FrameEncoder does. Datagram semantics as protocol.mavlink.FrameParser:
 * bytes left inside a frame at the end of a datagram are a truncated frame (parser reset).
 * The library is single-instance: one struct mav_link per process.
 */
#ifndef TFR_MAV_LINK_H
#define TFR_MAV_LINK_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tfr/mavlink.h"

/** Rejection reasons; names equal protocol.mavlink.Reject values. */
enum mav_reject {
    MAV_REJ_BAD_MAGIC, MAV_REJ_MAVLINK1, MAV_REJ_TRUNCATED, MAV_REJ_BAD_CRC, MAV_REJ_UNKNOWN_MSGID,
    MAV_REJ_UNSIGNED, MAV_REJ_BAD_SIGNATURE, MAV_REJ_REPLAY, MAV_REJ_STALE_STREAM, MAV_REJ_N
};

struct mav_link {
    uint8_t sysid, compid;
    bool signing_on;
    uint64_t epoch_offset;   /**< [10 us] added to sim time (0: MAVLink epoch = sim t 0) */
    bool stream;             /**< byte stream (serial): a frame may span calls, never "truncated" */
    uint32_t accepted;
    uint32_t rejected[MAV_REJ_N];
    uint32_t sent;
};

/** A verified frame (callback of mav_link_parse). frame/len: its bytes as received (for logs; valid during the call). */
typedef void (*mav_link_rx_fn)(void *ctx, const mavlink_message_t *msg, const uint8_t *frame, size_t len);
/** A refused frame: reason, message id (0 if unknown). */
typedef void (*mav_link_bad_fn)(void *ctx, enum mav_reject reason, uint32_t msgid);

/**
 * Initialise. key: 32-byte secret (NULL: unsigned link, tests only). link_id: our outgoing link id.
 * Returns 0.
 */
int mav_link_init(struct mav_link *l, const uint8_t *key, uint8_t link_id, uint8_t sysid, uint8_t compid);

/** Parse one datagram (or, with l->stream, the next bytes of a stream); calls rx / bad per frame
 *  (either may be NULL). Never fails on input bytes. */
void mav_link_parse(struct mav_link *l, const uint8_t *data, size_t len, mav_link_rx_fn rx, mav_link_bad_fn bad,
                    void *ctx);

/** Signing timestamp for sim time t [s]: epoch_offset + floor(t * 1e5 + 1e-6). */
uint64_t mav_link_sim_timestamp(const struct mav_link *l, double t_sim);

/* Encode + sign one message at sim time t [s] into buf (>= MAVLINK_MAX_PACKET_LEN); return its length. */
size_t mav_link_encode_ack(struct mav_link *l, const mavlink_tfr_schedule_ack_t *m, double t, uint8_t *buf);
size_t mav_link_encode_command_ack(struct mav_link *l, const mavlink_tfr_command_ack_t *m, double t, uint8_t *buf);
size_t mav_link_encode_request(struct mav_link *l, const mavlink_tfr_schedule_request_t *m, double t, uint8_t *buf);
size_t mav_link_encode_estimate(struct mav_link *l, const mavlink_tfr_state_estimate_t *m, double t, uint8_t *buf);
size_t mav_link_encode_health(struct mav_link *l, const mavlink_tfr_thruster_health_t *m, double t, uint8_t *buf);
size_t mav_link_encode_heartbeat(struct mav_link *l, const mavlink_heartbeat_t *m, double t, uint8_t *buf);
size_t mav_link_encode_schedule(struct mav_link *l, const mavlink_tfr_schedule_t *m, double t, uint8_t *buf);

/**
 * key[32] = SHA-256 of the passphrase bytes pass[len], as MAVProxy's `signing key PASSPHRASE` and
 * protocol.mavlink.key_from_passphrase derive it (the mavgen library's SHA-256, all 32 bytes).
 */
void mav_link_key_from_passphrase(const char *pass, size_t len, uint8_t key[32]);

/** protocol.mavlink.Reject value of a reason ("unsigned", "bad_signature", ...). */
const char *mav_reject_name(enum mav_reject r);

#endif
