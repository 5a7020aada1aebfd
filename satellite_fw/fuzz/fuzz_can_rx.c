/*
 * libFuzzer target: CAN frame decoding (can_rx_push, the cantools unpackers) and what the firmware
 * does with a decoded period, as main.c's on_can_item: can_period_sample -> loop_step (estimator,
 * safe mode, on-times) -> THR_CMD / FW_HEARTBEAT frames -> LAWICEL lines.
 *
 * Input: byte 0 = configuration (bit 0 vehicle 6dof/3dof, bit 1 safe mode null/fallback, bits 2-3
 * update factor - 1, bit 4 the ground was heard at the first period, so a silent link later means
 * safe mode on the fuzzed states), then 11-byte records: id selector, flags, dlc, 8 data bytes.
 * flags: bit 4 a raw 11-bit id instead of one of the database's, (flags & 3) == 3 extended,
 * (flags & 12) == 12 remote, bit 6 dlc from the record (else 8). Selector 0xFF: a gyro burst, the
 * vehicle's n_gyro SENS_RATE frames sub = 0..n_gyro-1 (the record's bytes, the sub field set and
 * the rates varied per sample), as the plant sends them each period.
 * Oracles: a frame is rejected (and counted) exactly when it is extended, remote, not 8 bytes, of
 * an id the firmware does not receive, or a SENS_RATE after a sync whose sub is not below n_gyro;
 * a completed period carries n_gyro gyro samples, everything finite; the THR_STATUS fault bits reach the loop (as in main.c); the on-times are finite,
 * within [0, window], 0 for failed thrusters; THR_CMD frames unpack to the period's k and to the
 * on-times (0.1 ms units); every transmitted frame formats as a LAWICEL line; every event formats
 * as a JSON line.
 */
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "can_io.h"
#include "fuzz_input.h"
#include "loop.h"
#include "tfr_can.h"
#include "tfr_err.h"

static const uint32_t rx_ids[] = {TFR_CAN_THR_STATUS_FRAME_ID, TFR_CAN_PLANT_HEARTBEAT_FRAME_ID,
                                  TFR_CAN_PLANT_SYNC_FRAME_ID, TFR_CAN_SENS_POS_FRAME_ID,
                                  TFR_CAN_SENS_VEL_FRAME_ID, TFR_CAN_SENS_ATT_FRAME_ID,
                                  TFR_CAN_SENS_RATE_FRAME_ID};
static const uint32_t other_ids[] = {TFR_CAN_THR_CMD_1_FRAME_ID, TFR_CAN_THR_CMD_2_FRAME_ID,
                                     TFR_CAN_THR_CMD_3_FRAME_ID, TFR_CAN_FW_HEARTBEAT_FRAME_ID};
#define N_RX (sizeof rx_ids / sizeof rx_ids[0])

static bool is_rx_id(uint32_t id)
{
    for (size_t i = 0; i < N_RX; i++)
        if (rx_ids[i] == id) return true;
    return false;
}

/* THR_CMD frame fi unpacked: k16 and the four raw on-times [0.1 ms]. */
static void unpack_cmd(int fi, const struct tfr_can_frame *f, uint16_t *k16, uint16_t on[4])
{
    if (fi == 0) {
        struct tfr_can_thr_cmd_1_t m;
        FUZZ_CHECK(f->id == TFR_CAN_THR_CMD_1_FRAME_ID && tfr_can_thr_cmd_1_unpack(&m, f->data, 8) == 0);
        *k16 = m.k16, on[0] = m.on_1, on[1] = m.on_2, on[2] = m.on_3, on[3] = m.on_4;
    } else if (fi == 1) {
        struct tfr_can_thr_cmd_2_t m;
        FUZZ_CHECK(f->id == TFR_CAN_THR_CMD_2_FRAME_ID && tfr_can_thr_cmd_2_unpack(&m, f->data, 8) == 0);
        *k16 = m.k16, on[0] = m.on_5, on[1] = m.on_6, on[2] = m.on_7, on[3] = m.on_8;
    } else {
        struct tfr_can_thr_cmd_3_t m;
        FUZZ_CHECK(f->id == TFR_CAN_THR_CMD_3_FRAME_ID && tfr_can_thr_cmd_3_unpack(&m, f->data, 8) == 0);
        *k16 = m.k16, on[0] = m.on_9, on[1] = m.on_10, on[2] = m.on_11, on[3] = m.on_12;
    }
}

static void check_period(struct loop *lp, const struct tfr_vehicle *v, const struct can_period *p, uint16_t fault_bits,
                         int n_heard)
{
    FUZZ_CHECK(p->have_rate && p->n_gyro == (v->n_gyro > 0 ? v->n_gyro : 1));
    for (int i = 0; i < 3; i++) FUZZ_CHECK(isfinite(p->pos[i]) && isfinite(p->w[i]));
    for (int i = 0; i < 4; i++) FUZZ_CHECK(isfinite(p->q[i]));
    for (int j = 0; j < p->n_gyro; j++)
        for (int i = 0; i < 3; i++) FUZZ_CHECK(isfinite(p->gyro[j][i]));
    struct loop_in in = {.k = p->k, .t = p->t, .fault_bits = fault_bits, .n_heard = n_heard};
    can_period_sample(v, p, &in.sample);
    static struct loop_out out;
    FUZZ_CHECK(loop_step(lp, &in, &out) == 0);
    FUZZ_CHECK(out.n_msgs <= LOOP_MAX_MSGS && out.n_events <= LOOP_MAX_EVENTS && out.mode <= SAT_LOCAL);
    for (int i = 0; i < TFR_MAX_THRUSTERS; i++) {
        FUZZ_CHECK(isfinite(out.on_times[i]) && out.on_times[i] >= 0.0 && out.on_times[i] <= v->window_s);
        if (i >= v->n_thrusters || (lp->failed >> i & 1u)) FUZZ_CHECK(out.on_times[i] == 0.0);
    }
    char line[512];
    for (int i = 0; i < out.n_events; i++)
        FUZZ_CHECK(loop_event_format_json(lp, &out.events[i], p->k, p->t, line, sizeof line) > 0);
    struct tfr_can_frame f[4];
    int nf = can_tx_thruster_cmd(v, p->k, out.on_times, f);
    FUZZ_CHECK(nf == (v->n_thrusters + 3) / 4);
    for (int fi = 0; fi < nf; fi++) {
        uint16_t k16, on[4];
        unpack_cmd(fi, &f[fi], &k16, on);
        FUZZ_CHECK(k16 == (uint16_t)(p->k & 0xFFFF));
        for (int j = 0; j < 4; j++) {
            int t = 4 * fi + j;
            double want = t < v->n_thrusters ? out.on_times[t] : 0.0;
            FUZZ_CHECK(fabs(on[j] * 1e-4 - want) <= 0.5e-4 + 1e-12); /* rounded to 0.1 ms */
        }
    }
    nf += can_tx_fw_heartbeat(7, out.mode, p->k, 70000, &f[nf]);
    for (int i = 0; i < nf; i++) {
        char buf[LAWICEL_FRAME_MAX];
        FUZZ_CHECK(lawicel_frame_format(&f[i], buf, sizeof buf) == 1 + 3 + 1 + 16 + 1);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct fz in = {data, size};
    uint8_t cfg = fz_u8(&in);
    const struct tfr_vehicle *v = vehicle_find(cfg & 1 ? "3dof" : "6dof");
    FUZZ_CHECK(v != NULL);
    int c_max = 48 / v->n_thrusters < LOOP_MAX_C ? 48 / v->n_thrusters : LOOP_MAX_C;
    struct loop_cfg lc = {.update_factor = 1 + ((cfg >> 2) & 3) % c_max, .link_timeout_s = 3.0,
                          .safe = cfg & 2 ? SAFE_NULL : SAFE_FALLBACK, .health_every = 10};
    static struct loop lp;
    FUZZ_CHECK(loop_init(&lp, v, &lc) == 0);
    struct can_rx s;
    can_rx_init(&s);
    s.n_gyro = v->n_gyro; /* as main.c */
    int n_gyro = v->n_gyro > 0 ? v->n_gyro : 1, periods = 0;
    while (!fz_empty(&in)) {
        uint8_t sel = fz_u8(&in), flags = fz_u8(&in), dlc = fz_u8(&in);
        struct tfr_can_frame f = {0};
        f.id = flags & 0x10 ? ((uint32_t)sel << 3 | flags >> 5) & 0x7FF
                            : (sel & 0x80 ? other_ids[sel % 4] : rx_ids[sel % N_RX]);
        f.ext = (flags & 3) == 3;
        f.rtr = (flags & 12) == 12;
        f.dlc = flags & 0x40 ? dlc % 16 : 8; /* a classic CAN dlc field holds 0..15 */
        fz_bytes(&in, f.data, 8);
        bool burst = sel == 0xFF;
        if (burst) f = (struct tfr_can_frame){.id = TFR_CAN_SENS_RATE_FRAME_ID, .dlc = 8, .data = {f.data[0],
            f.data[1], f.data[2], f.data[3], f.data[4], f.data[5], f.data[6], f.data[7]}};
        for (int j = 0; j < (burst ? n_gyro : 1); j++) {
            if (burst) {
                f.data[1] = (uint8_t)((f.data[1] & 0x07) | j << 3); /* SENS_RATE.sub: bits 11..15 */
                f.data[2] = (uint8_t)(f.data[2] + j);
            }
            uint32_t errors = s.rx_errors;
            bool synced = s.synced;
            struct can_period p;
            int rc = can_rx_push(&s, &f, &p);
            int sub = f.data[1] >> 3;
            bool valid = !f.ext && !f.rtr && f.dlc == 8 && is_rx_id(f.id) &&
                         !(f.id == TFR_CAN_SENS_RATE_FRAME_ID && synced && sub >= n_gyro);
            FUZZ_CHECK(valid ? rc == 0 || rc == 1 : rc == -TFR_EPROTO);
            FUZZ_CHECK(s.rx_errors == errors + (rc < 0));
            if (rc == 1) {
                FUZZ_CHECK(f.id == TFR_CAN_SENS_RATE_FRAME_ID && sub == n_gyro - 1);
                check_period(&lp, v, &p, s.fault_bits, periods == 0 && (cfg & 0x10));
                periods++;
            }
        }
    }
    return 0;
}
