/* TFR CAN frames <-> firmware data via the cantools-generated pack/unpack (can_io.h). */
#include "can_io.h"

#include <math.h>
#include <string.h>

#include "tfr_can.h"
#include "tfr_err.h"

void can_rx_init(struct can_rx *s) { memset(s, 0, sizeof *s); }

static int reject(struct can_rx *s)
{
    s->rx_errors++;
    return -TFR_EPROTO;
}

int can_rx_push(struct can_rx *s, const struct tfr_can_frame *f, struct can_period *out)
{
    if (f->ext || f->rtr || f->dlc != 8) return reject(s);
    switch (f->id) {
    case TFR_CAN_THR_STATUS_FRAME_ID: {
        struct tfr_can_thr_status_t m;
        if (tfr_can_thr_status_unpack(&m, f->data, f->dlc) != 0) return reject(s);
        s->fault_bits = m.fault_mask;
        break;
    }
    case TFR_CAN_PLANT_HEARTBEAT_FRAME_ID: {
        struct tfr_can_plant_heartbeat_t m;
        if (tfr_can_plant_heartbeat_unpack(&m, f->data, f->dlc) != 0) return reject(s);
        break;
    }
    case TFR_CAN_PLANT_SYNC_FRAME_ID: {
        struct tfr_can_plant_sync_t m;
        if (tfr_can_plant_sync_unpack(&m, f->data, f->dlc) != 0) return reject(s);
        memset(&s->p, 0, sizeof s->p);
        s->p.k = (int64_t)m.k;
        s->p.t = (double)m.time_us * 1e-6;
        s->synced = true;
        break;
    }
    case TFR_CAN_SENS_POS_FRAME_ID: {
        struct tfr_can_sens_pos_t m;
        if (tfr_can_sens_pos_unpack(&m, f->data, f->dlc) != 0) return reject(s);
        if (!s->synced) break;
        s->p.pos[0] = tfr_can_sens_pos_r_x_decode(m.r_x);
        s->p.pos[1] = tfr_can_sens_pos_r_y_decode(m.r_y);
        s->p.pos[2] = tfr_can_sens_pos_r_z_decode(m.r_z);
        s->p.have_pos = true;
        break;
    }
    case TFR_CAN_SENS_VEL_FRAME_ID: { /* velocity is not measured (valid = 0): not used */
        struct tfr_can_sens_vel_t m;
        if (tfr_can_sens_vel_unpack(&m, f->data, f->dlc) != 0) return reject(s);
        break;
    }
    case TFR_CAN_SENS_ATT_FRAME_ID: {
        struct tfr_can_sens_att_t m;
        if (tfr_can_sens_att_unpack(&m, f->data, f->dlc) != 0) return reject(s);
        if (!s->synced) break;
        s->p.q[0] = tfr_can_sens_att_q1_decode(m.q1);
        s->p.q[1] = tfr_can_sens_att_q2_decode(m.q2);
        s->p.q[2] = tfr_can_sens_att_q3_decode(m.q3);
        s->p.q[3] = tfr_can_sens_att_q4_decode(m.q4);
        s->p.have_att = true;
        break;
    }
    case TFR_CAN_SENS_RATE_FRAME_ID: {
        struct tfr_can_sens_rate_t m;
        if (tfr_can_sens_rate_unpack(&m, f->data, f->dlc) != 0) return reject(s);
        if (!s->synced) break;
        int n = s->n_gyro > 0 ? s->n_gyro : 1, j = m.sub;
        if (j >= n || j >= TFR_MAX_GYRO) return reject(s);
        s->p.gyro[j][0] = s->p.w[0] = tfr_can_sens_rate_w_x_decode(m.w_x);
        s->p.gyro[j][1] = s->p.w[1] = tfr_can_sens_rate_w_y_decode(m.w_y);
        s->p.gyro[j][2] = s->p.w[2] = tfr_can_sens_rate_w_z_decode(m.w_z);
        s->p.gyro_seen |= 1u << j;
        if (j != n - 1) break;
        s->p.have_rate = true;
        s->synced = false;
        if (s->p.gyro_seen != (n == 32 ? 0xFFFFFFFFu : (1u << n) - 1u)) {
            s->incomplete++;
            break;
        }
        s->p.n_gyro = n;
        *out = s->p;
        s->frames++;
        return 1;
    }
    default:
        return reject(s);
    }
    s->frames++;
    return 0;
}

void can_period_sample(const struct tfr_vehicle *v, const struct can_period *p, struct est_sample *s)
{
    memset(s, 0, sizeof *s);
    s->no_fix = !(p->have_pos && p->have_att);
    s->n_gyro = p->n_gyro;
    if (v->dof == 6) {
        memcpy(s->pos, p->pos, sizeof s->pos);
        memcpy(s->att, p->q, sizeof s->att);
        memcpy(s->rate, p->w, sizeof s->rate);
        memcpy(s->gyro, p->gyro, sizeof s->gyro);
    } else {
        s->pos[0] = p->pos[0];
        s->pos[1] = p->pos[1];
        s->att[0] = 2.0 * atan2(p->q[2], p->q[3]);
        s->rate[0] = p->w[2];
        for (int j = 0; j < p->n_gyro && j < TFR_MAX_GYRO; j++) s->gyro[j][0] = p->gyro[j][2];
    }
}

/* [s] -> raw 0.1 ms units as cantools encodes: round((on * 1e3) / 0.1), ties to even, clipped 0..4095. */
static uint16_t on_raw(double on_s)
{
    double ms = on_s * 1e3;
    if (!(ms > 0.0)) return 0;
    if (ms > 409.5) ms = 409.5;
    return (uint16_t)nearbyint(ms / 0.1);
}

int can_tx_thruster_cmd(const struct tfr_vehicle *v, int64_t k, const double *on_s, struct tfr_can_frame *out)
{
    double on[12] = {0};
    for (int i = 0; i < v->n_thrusters && i < 12; i++) on[i] = on_s[i];
    uint16_t k16 = (uint16_t)(k & 0xFFFF);
    int n_frames = (v->n_thrusters + 3) / 4;
    for (int fi = 0; fi < n_frames; fi++) {
        struct tfr_can_frame *f = &out[fi];
        memset(f, 0, sizeof *f);
        f->dlc = 8;
        const double *o = &on[4 * fi];
        if (fi == 0) {
            struct tfr_can_thr_cmd_1_t m = {k16, on_raw(o[0]), on_raw(o[1]), on_raw(o[2]), on_raw(o[3])};
            f->id = TFR_CAN_THR_CMD_1_FRAME_ID;
            tfr_can_thr_cmd_1_pack(f->data, &m, sizeof f->data);
        } else if (fi == 1) {
            struct tfr_can_thr_cmd_2_t m = {k16, on_raw(o[0]), on_raw(o[1]), on_raw(o[2]), on_raw(o[3])};
            f->id = TFR_CAN_THR_CMD_2_FRAME_ID;
            tfr_can_thr_cmd_2_pack(f->data, &m, sizeof f->data);
        } else {
            struct tfr_can_thr_cmd_3_t m = {k16, on_raw(o[0]), on_raw(o[1]), on_raw(o[2]), on_raw(o[3])};
            f->id = TFR_CAN_THR_CMD_3_FRAME_ID;
            tfr_can_thr_cmd_3_pack(f->data, &m, sizeof f->data);
        }
    }
    return n_frames;
}

int can_tx_fw_heartbeat(uint32_t seq, uint8_t mode, int64_t k, uint32_t rx_errors, struct tfr_can_frame *out)
{
    struct tfr_can_fw_heartbeat_t m = {.seq = (uint8_t)(seq & 0xFF), .mode = mode, .k = (uint32_t)(k & 0xFFFFFF),
                                       .rx_errors = (uint16_t)(rx_errors > 65535 ? 65535 : rx_errors)};
    memset(out, 0, sizeof *out);
    out->id = TFR_CAN_FW_HEARTBEAT_FRAME_ID;
    out->dlc = 8;
    tfr_can_fw_heartbeat_pack(out->data, &m, sizeof out->data);
    return 1;
}
