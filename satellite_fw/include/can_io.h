/**
 * @file can_io.h
 * @brief The TFR CAN frames (protocol/tfr.dbc, via the cantools-generated C) <-> firmware data.
 *
 * Receive: the plant sends per period THR_STATUS, PLANT_HEARTBEAT, PLANT_SYNC(k), then the global fix
 * when the period has one (SENS_POS, SENS_VEL, SENS_ATT) and the gyro samples SENS_RATE sub = 0..N-1;
 * the SENS_RATE with sub = n_gyro - 1 after a PLANT_SYNC completes the period (as the Python twin:
 * sensor frames before any sync are ignored; a period missing a gyro sample is dropped and counted;
 * a period without POS and ATT has no fix).
 * Frames that are extended, remote, of unknown id or of the wrong length are rejected and counted.
 * Transmit: THR_CMD_1..n (on-times [s] -> 0.1 ms units, rounded as cantools does) and FW_HEARTBEAT.
 * Pure, fixed memory.
 */
#ifndef TFR_CAN_IO_H
#define TFR_CAN_IO_H

#include <stdbool.h>
#include <stdint.h>

#include "estimator.h"
#include "lawicel.h"
#include "vehicle.h"

struct can_period {
    int64_t k;
    double t;            /**< [s sim] = PLANT_SYNC.time_us * 1e-6 */
    bool have_pos, have_att, have_rate;
    double pos[3], q[4], w[3];   /**< fix position, attitude; w = the last gyro sample */
    uint32_t gyro_seen;          /**< bit j: SENS_RATE sub = j arrived */
    double gyro[TFR_MAX_GYRO][3];
    int n_gyro;
};

struct can_rx {
    bool synced;             /**< a PLANT_SYNC opened the current period */
    struct can_period p;
    uint16_t fault_bits;     /**< latest THR_STATUS.fault_mask */
    uint32_t frames;         /**< frames decoded */
    uint32_t rx_errors;      /**< frames rejected */
    uint32_t incomplete;     /**< periods dropped for a missing sensor frame */
    int n_gyro;              /**< gyro samples per period (vehicle n_gyro); <= 0 counts as 1 */
};

void can_rx_init(struct can_rx *s);

/**
 * Decode one received frame. Returns 1 when it completed a period (*out filled), 0 when consumed,
 * -TFR_EPROTO when rejected (counted in rx_errors).
 */
int can_rx_push(struct can_rx *s, const struct tfr_can_frame *f, struct can_period *out);

/** The estimator sample of a period: 6DOF r, q, w; 3DOF [x y], theta = 2 atan2(q3, q4), w_z. */
void can_period_sample(const struct tfr_vehicle *v, const struct can_period *p, struct est_sample *s);

/** THR_CMD frames for period k (on_s[n_thrusters] [s], clipped to 0..409.5 ms). Returns the count (2 or 3). */
int can_tx_thruster_cmd(const struct tfr_vehicle *v, int64_t k, const double *on_s, struct tfr_can_frame *out);

/** FW_HEARTBEAT frame. rx_errors saturates at 65535. Returns 1. */
int can_tx_fw_heartbeat(uint32_t seq, uint8_t mode, int64_t k, uint32_t rx_errors, struct tfr_can_frame *out);

#endif
