/*
 * tfr_fw: the satellite flight software as a Linux process (the C twin of
 * satellite_fw/emulated/process.py, same command line and handshake).
 *
 *   tfr_fw --vehicle 3dof --can /dev/pts/N --mav-peer PORT --key link.key [--update-factor C]
 *          [--mav udpin:HOST:PORT|udpout:HOST:PORT|serial:DEVICE:BAUD] [--passphrase-file F] [--signing-epoch S]
 *          [--link-timeout S] [--hold-periods N] [--safe-mode fallback|null] [--out DIR]
 *          [--ready-file F] [--idle-exit S]
 *
 * Start-up: load the key (64 hex, mode 0600), open the plant's slcan pty (C/S6/O), bind UDP on
 * 127.0.0.1, then write the ready file {"port": our UDP port, "pid": ...} (atomically).
 * Per period (SENS_RATE after PLANT_SYNC): drain UDP, loop_step, send the MAVLink messages FIRST
 * (+ HEARTBEAT), then THR_CMD_1..n and FW_HEARTBEAT (a lockstep plant that saw the command knows
 * the relay already holds the period's frames). One poll() loop, nothing blocks.
 * Exit 0 on SIGTERM/SIGINT or after --idle-exit wall seconds without CAN (a plant that closed the pty
 * counts as silent: as the twin, the process stays up until told); then writes DIR/satellite.json
 * (stats, verdicts, wire rejections, cycle times).
 * Outputs in --out: satellite_events.jsonl, satellite.tlog (sent and accepted frames), satellite.json.
 * Exit 2 with "tfr_fw: error: ..." on bad arguments or start-up failure.
 */
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "can_io.h"
#include "conn_str.h"
#include "hal_can.h"
#include "hal_link.h"
#include "keyfile.h"
#include "loop.h"
#include "mav_link.h"
#include "tfr_err.h"

#define SAT_SYSID 1
#define SAT_COMPID 1
#define SAT_LINK_ID 1
#define MAX_CYCLES 8192

struct opts {
    const char *vehicle, *can, *key, *passphrase, *out, *ready;
    int mav_peer, update_factor, hold_periods;
    double link_timeout, idle_exit, signing_epoch;
    struct conn_spec mav_spec; /* --mav CONN, or udpout:127.0.0.1:PEER from --mav-peer */
    bool have_mav;
    enum safe_kind safe;
};

struct app {
    struct opts o;
    const struct tfr_vehicle *v;
    struct loop loop;
    struct loop_out out;
    struct mav_link ml;
    struct hal_can can;
    struct hal_link udp; /* the MAVLink link: UDP or serial (hal_link.h) */
    struct can_rx crx;
    int n_heard, n_parts, n_bad, n_cmds;
    mavlink_tfr_schedule_t parts[LOOP_MAX_RX];
    struct loop_cmd cmds[LOOP_MAX_CMDS];
    struct loop_bad bad[LOOP_MAX_BAD];
    uint32_t rx_overflow, periods, hb_seq, n_cycles;
    uint32_t cycles_us[MAX_CYCLES];
    double cycle_sum_us, cycle_max_us;
    uint32_t compute_ns[MAX_CYCLES]; /**< loop_step alone (the GN&C compute of one period) [ns] */
    double t_now;
    double last_can_rx;
    FILE *events, *tlog;
    char path_json[4096];
};

static volatile sig_atomic_t stop_flag;
static void on_signal(int sig) { stop_flag = sig; }

static double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void die(const char *fmt, const char *a)
{
    fprintf(stderr, "tfr_fw: error: ");
    fprintf(stderr, fmt, a);
    fputc('\n', stderr);
    exit(2);
}

static long parse_long(const char *s, const char *opt, long lo, long hi)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi) {
        fprintf(stderr, "tfr_fw: error: %s must be an integer in %ld..%ld, got '%s'\n", opt, lo, hi, s);
        exit(2);
    }
    return v;
}

static double parse_double(const char *s, const char *opt, double lo)
{
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (errno || end == s || *end || !isfinite(v) || v < lo) {
        fprintf(stderr, "tfr_fw: error: %s must be a finite number >= %g, got '%s'\n", opt, lo, s);
        exit(2);
    }
    return v;
}

static void usage(FILE *f)
{
    fputs("usage: tfr_fw --can PTY (--mav-peer PORT | --mav CONN) (--key FILE | --passphrase-file FILE)\n"
          "              [--signing-epoch UNIX_S] [--vehicle 6dof|3dof] [--update-factor C]\n"
          "              [--link-timeout S] [--hold-periods N] [--safe-mode fallback|null] [--out DIR]\n"
          "              [--ready-file FILE] [--idle-exit S]\n"
          "C firmware of the satellite: CAN (slcan pty) to the plant, signed MAVLink 2 (UDP 127.0.0.1) to the ground.\n",
          f);
}

static struct opts parse_args(int argc, char **argv)
{
    struct opts o = {.vehicle = "6dof", .link_timeout = 3.0, .idle_exit = 60.0, .safe = SAFE_FALLBACK};
    enum { O_VEH = 1, O_CAN, O_PEER, O_KEY, O_C, O_LT, O_HOLD, O_SAFE, O_OUT, O_READY, O_IDLE, O_HELP, O_MAV, O_PASS,
           O_EPOCH };
    static const struct option lo[] = {
        {"vehicle", 1, 0, O_VEH}, {"can", 1, 0, O_CAN}, {"mav-peer", 1, 0, O_PEER}, {"key", 1, 0, O_KEY},
        {"update-factor", 1, 0, O_C}, {"link-timeout", 1, 0, O_LT}, {"hold-periods", 1, 0, O_HOLD},
        {"safe-mode", 1, 0, O_SAFE}, {"out", 1, 0, O_OUT}, {"ready-file", 1, 0, O_READY},
        {"idle-exit", 1, 0, O_IDLE}, {"help", 0, 0, O_HELP}, {"mav", 1, 0, O_MAV}, {"passphrase-file", 1, 0, O_PASS},
        {"signing-epoch", 1, 0, O_EPOCH}, {0, 0, 0, 0}};
    char err[512];
    int c;
    opterr = 0;
    while ((c = getopt_long(argc, argv, "", lo, NULL)) != -1) {
        switch (c) {
        case O_VEH: o.vehicle = optarg; break;
        case O_CAN: o.can = optarg; break;
        case O_PEER: o.mav_peer = (int)parse_long(optarg, "--mav-peer", 1, 65535); break;
        case O_KEY: o.key = optarg; break;
        case O_C: o.update_factor = (int)parse_long(optarg, "--update-factor", 1, LOOP_MAX_C); break;
        case O_LT: o.link_timeout = parse_double(optarg, "--link-timeout", 0.0); break;
        case O_HOLD: o.hold_periods = (int)parse_long(optarg, "--hold-periods", 1, 100000); break;
        case O_SAFE:
            if (strcmp(optarg, "fallback") == 0) o.safe = SAFE_FALLBACK;
            else if (strcmp(optarg, "null") == 0) o.safe = SAFE_NULL;
            else die("--safe-mode must be fallback or null, got '%s'", optarg);
            break;
        case O_OUT: o.out = optarg; break;
        case O_READY: o.ready = optarg; break;
        case O_IDLE: o.idle_exit = parse_double(optarg, "--idle-exit", 0.001); break;
        case O_MAV:
            if (conn_parse(optarg, &o.mav_spec, err, sizeof err) != 0) die("%s", err);
            o.have_mav = true;
            break;
        case O_PASS: o.passphrase = optarg; break;
        case O_EPOCH: o.signing_epoch = parse_double(optarg, "--signing-epoch", 1420070400.0); break;
        case O_HELP: usage(stdout); exit(0);
        default:
            usage(stderr);
            die("unknown or incomplete option '%s'", argv[optind - 1]);
        }
    }
    if (optind < argc) die("unexpected argument '%s'", argv[optind]);
    if (!o.can) die("%s", "--can PTY is required (the plant's slcan pty)");
    if (!o.mav_peer == !o.have_mav)
        die("%s", "give exactly one of --mav CONN (udpin:HOST:PORT, udpout:HOST:PORT, serial:DEVICE:BAUD) or "
                  "--mav-peer PORT (UDP port of the link relay on 127.0.0.1)");
    if (o.mav_peer) {
        o.mav_spec = (struct conn_spec){.kind = CONN_UDPOUT, .ip = {127, 0, 0, 1}, .port = (uint16_t)o.mav_peer};
    }
    if (!o.key && !o.passphrase)
        die("%s", "--key FILE is required: the firmware never runs an unsigned link (or --passphrase-file FILE)");
    if (o.key && o.passphrase) die("%s", "give exactly one of --key FILE or --passphrase-file FILE");
    return o;
}

static int mkdirs(const char *path)
{
    char tmp[4096];
    if (snprintf(tmp, sizeof tmp, "%s", path) >= (int)sizeof tmp) return -1;
    for (char *p = tmp + 1; *p; p++)
        if (*p == '/') {
            *p = 0;
            if (mkdir(tmp, 0755) != 0 && errno != EEXIST) return -1;
            *p = '/';
        }
    return mkdir(tmp, 0755) != 0 && errno != EEXIST ? -1 : 0;
}

static FILE *open_out(const struct app *a, const char *name, const char *mode)
{
    char p[4096];
    snprintf(p, sizeof p, "%s/%s", a->o.out, name);
    FILE *f = fopen(p, mode);
    if (!f) die("cannot write %s", p);
    return f;
}

static void tlog_write(struct app *a, const uint8_t *frame, size_t len)
{
    if (!a->tlog) return;
    uint64_t us = (uint64_t)llround(a->t_now * 1e6);
    uint8_t rec[8 + MAVLINK_MAX_PACKET_LEN];
    for (int i = 0; i < 8; i++) rec[i] = (uint8_t)(us >> (56 - 8 * i)); /* big-endian, pymavlink .tlog */
    memcpy(rec + 8, frame, len);
    fwrite(rec, 1, 8 + len, a->tlog);
    fflush(a->tlog);
}

/* ----------------------------------------------------------------- MAVLink in */
static void on_mav_rx(void *ctx, const mavlink_message_t *msg, const uint8_t *frame, size_t len)
{
    struct app *a = ctx;
    a->n_heard++;
    tlog_write(a, frame, len);
    if (msg->msgid == MAVLINK_MSG_ID_TFR_TARGET_STATE || msg->msgid == MAVLINK_MSG_ID_TFR_CONTROLLER_SELECT ||
        msg->msgid == MAVLINK_MSG_ID_TFR_FAILURE_MASK) {
        if (a->n_cmds >= LOOP_MAX_CMDS) {
            a->rx_overflow++;
            return;
        }
        struct loop_cmd *c = &a->cmds[a->n_cmds++];
        c->msgid = msg->msgid;
        if (msg->msgid == MAVLINK_MSG_ID_TFR_TARGET_STATE) mavlink_msg_tfr_target_state_decode(msg, &c->u.target);
        else if (msg->msgid == MAVLINK_MSG_ID_TFR_CONTROLLER_SELECT)
            mavlink_msg_tfr_controller_select_decode(msg, &c->u.select);
        else mavlink_msg_tfr_failure_mask_decode(msg, &c->u.mask);
        return;
    }
    if (msg->msgid != MAVLINK_MSG_ID_TFR_SCHEDULE) return;
    if (a->n_parts >= LOOP_MAX_RX) {
        a->rx_overflow++;
        return;
    }
    mavlink_msg_tfr_schedule_decode(msg, &a->parts[a->n_parts++]);
}

static void on_mav_bad(void *ctx, enum mav_reject r, uint32_t msgid)
{
    struct app *a = ctx;
    int res = r == MAV_REJ_UNSIGNED ? TFR_ESCHED_UNSIGNED
            : r == MAV_REJ_BAD_SIGNATURE ? TFR_ESCHED_BAD_SIGNATURE
            : (r == MAV_REJ_REPLAY || r == MAV_REJ_STALE_STREAM) ? TFR_ESCHED_REPLAY : 0;
    if (res == 0 || msgid != MAVLINK_MSG_ID_TFR_SCHEDULE) return;
    if (a->n_bad >= LOOP_MAX_BAD) {
        a->rx_overflow++;
        return;
    }
    a->bad[a->n_bad++] = (struct loop_bad){msgid, res};
}

static void drain_udp(struct app *a)
{
    static uint8_t buf[65536];
    for (int i = 0; i < 1000; i++) {
        ssize_t n = hal_link_recv(&a->udp, buf, sizeof buf);
        if (n < 0) break;
        mav_link_parse(&a->ml, buf, (size_t)n, on_mav_rx, on_mav_bad, a);
    }
}

/* ----------------------------------------------------------------- one period */
static void send_mav(struct app *a, const struct loop_msg *m, double t)
{
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    size_t n = 0;
    switch (m->kind) {
    case LOOP_MSG_ACK: n = mav_link_encode_ack(&a->ml, &m->u.ack, t, buf); break;
    case LOOP_MSG_REQUEST: n = mav_link_encode_request(&a->ml, &m->u.req, t, buf); break;
    case LOOP_MSG_ESTIMATE: n = mav_link_encode_estimate(&a->ml, &m->u.est, t, buf); break;
    case LOOP_MSG_HEALTH: n = mav_link_encode_health(&a->ml, &m->u.health, t, buf); break;
    case LOOP_MSG_CMD_ACK: n = mav_link_encode_command_ack(&a->ml, &m->u.cmd_ack, t, buf); break;
    }
    hal_link_send(&a->udp, buf, n);
    tlog_write(a, buf, n);
}

static void run_period(struct app *a, const struct can_period *p)
{
    double t0 = mono_s();
    a->t_now = p->t;
    drain_udp(a);
    struct loop_in in = {.k = p->k, .t = p->t, .fault_bits = a->crx.fault_bits, .n_heard = a->n_heard,
                         .n_parts = a->n_parts, .parts = a->parts, .n_bad = a->n_bad, .bad = a->bad,
                         .n_cmds = a->n_cmds, .cmds = a->cmds};
    can_period_sample(a->v, p, &in.sample);
    double c0 = mono_s();
    loop_step(&a->loop, &in, &a->out);
    if (a->n_cycles < MAX_CYCLES) a->compute_ns[a->n_cycles] = (uint32_t)((mono_s() - c0) * 1e9);
    a->n_heard = a->n_parts = a->n_bad = a->n_cmds = 0;
    for (int i = 0; i < a->out.n_msgs; i++) send_mav(a, &a->out.msgs[i], p->t);
    mavlink_heartbeat_t hb = {.custom_mode = a->out.mode, .type = 0, .autopilot = 8, .base_mode = 0,
                              .system_status = 4, .mavlink_version = 3};
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    size_t n = mav_link_encode_heartbeat(&a->ml, &hb, p->t, buf);
    hal_link_send(&a->udp, buf, n);
    tlog_write(a, buf, n);
    struct tfr_can_frame f[4];
    int nf = can_tx_thruster_cmd(a->v, p->k, a->out.on_times, f);
    uint32_t rx_err = a->crx.rx_errors + a->can.rx.malformed;
    nf += can_tx_fw_heartbeat(a->hb_seq++, a->out.mode, p->k, rx_err, &f[nf]);
    for (int i = 0; i < nf; i++) hal_can_send(&a->can, &f[i]);
    double dt_us = (mono_s() - t0) * 1e6;
    if (a->n_cycles < MAX_CYCLES) a->cycles_us[a->n_cycles++] = (uint32_t)dt_us;
    a->cycle_sum_us += dt_us;
    if (dt_us > a->cycle_max_us) a->cycle_max_us = dt_us;
    a->periods++;
    if (a->events) {
        char line[512];
        for (int i = 0; i < a->out.n_events; i++)
            if (loop_event_format_json(&a->loop, &a->out.events[i], p->k, p->t, line, sizeof line) > 0)
                fprintf(a->events, "%s\n", line);
        fflush(a->events);
    }
}

static void on_can_item(void *ctx, enum lawicel_item kind, const struct tfr_can_frame *f)
{
    struct app *a = ctx;
    if (kind != LAWICEL_ITEM_FRAME) return; /* ok / z acks / BEL / malformed lines are counted by the HAL */
    struct can_period p;
    if (can_rx_push(&a->crx, f, &p) == 1) run_period(a, &p);
}

/* ----------------------------------------------------------------- outputs */
static int cmp_u32(const void *x, const void *y)
{
    uint32_t a = *(const uint32_t *)x, b = *(const uint32_t *)y;
    return a < b ? -1 : a > b;
}

static void write_summary(struct app *a)
{
    if (!a->o.out) return;
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s.tmp", a->path_json);
    FILE *f = fopen(tmp, "w");
    if (!f) {
        fprintf(stderr, "tfr_fw: cannot write %s\n", tmp);
        return;
    }
    const struct loop_stats *s = &a->loop.stats;
    fprintf(f, "{\n \"stats\": {\"requests\": %u, \"safe_periods\": %u, \"mpc_periods\": %u, \"idle_periods\": %u, "
               "\"safe_entries\": %u, \"link_lost_events\": %u, \"local_periods\": %u, \"commands\": %u, "
               "\"commands_refused\": %u, \"failed_commanded\": %u},\n \"schedules\": {",
            s->requests, s->safe_periods, s->mpc_periods, s->idle_periods, s->safe_entries, s->link_lost_events,
            s->local_periods, s->commands, s->commands_refused, s->failed_commanded);
    const char *sep = "";
    for (int r = 0; r < TFR_SCHED_N_RESULTS; r++)
        if (a->loop.buf.counts[r]) {
            fprintf(f, "%s\"%s\": %u", sep, tfr_sched_result_name(r), a->loop.buf.counts[r]);
            sep = ", ";
        }
    fprintf(f, "},\n \"rejected_total\": %u,\n \"wire_rejected\": {", a->loop.buf.rejected_total);
    sep = "";
    for (int r = 0; r < MAV_REJ_N; r++)
        if (a->ml.rejected[r]) {
            fprintf(f, "%s\"%s\": %u", sep, mav_reject_name((enum mav_reject)r), a->ml.rejected[r]);
            sep = ", ";
        }
    uint32_t p50 = 0, p95 = 0, c50 = 0, c95 = 0, cmax = 0;
    if (a->n_cycles) {
        uint32_t n = a->n_cycles;
        qsort(a->compute_ns, n, sizeof a->compute_ns[0], cmp_u32);
        c50 = a->compute_ns[n / 2];
        c95 = a->compute_ns[(n * 95) / 100 < n ? (n * 95) / 100 : n - 1];
        cmax = a->compute_ns[n - 1];
    }
    if (a->n_cycles) {
        qsort(a->cycles_us, a->n_cycles, sizeof a->cycles_us[0], cmp_u32);
        p50 = a->cycles_us[a->n_cycles / 2];
        p95 = a->cycles_us[(a->n_cycles * 95) / 100 < a->n_cycles ? (a->n_cycles * 95) / 100 : a->n_cycles - 1];
    }
    fprintf(f, "},\n \"accepted_frames\": %u,\n \"firmware\": {\"implementation\": \"c\", \"vehicle\": \"%s\", "
               "\"periods\": %u, \"safe_kind\": \"%s\",\n  \"cycle_us\": {\"mean\": %.1f, \"p50\": %u, \"p95\": %u, "
               "\"max\": %.1f},\n  \"compute_us\": {\"what\": \"loop_step (GN&C of one period), CLOCK_MONOTONIC\", "
               "\"p50\": %.3f, \"p95\": %.3f, \"max\": %.3f, \"controller\": \"%s\"},\n  \"can\": {\"rx_frames\": %u, \"rx_errors\": %u, \"malformed_lines\": %u, "
               "\"incomplete_periods\": %u, \"tx_frames\": %u, \"tx_dropped\": %u, \"tx_acks\": %u, \"nacks\": %u},\n"
               "  \"udp\": {\"port\": %u, \"sent\": %u, \"send_errors\": %u, \"rx_overflow\": %u, "
               "\"bytes_sent\": %llu, \"bytes_received\": %llu}}\n}\n",
            a->ml.accepted, a->v->name, a->periods, safe_mode_kind_name(a->o.safe),
            a->periods ? a->cycle_sum_us / a->periods : 0.0, p50, p95, a->cycle_max_us, c50 * 1e-3, c95 * 1e-3,
            cmax * 1e-3, onboard_name(a->loop.cmd.controller), a->crx.frames,
            a->crx.rx_errors, a->can.rx.malformed, a->crx.incomplete, a->can.tx_frames, a->can.tx_dropped,
            a->can.tx_acks, a->can.nacks, a->udp.port, a->udp.sent, a->udp.send_errors, a->rx_overflow,
            (unsigned long long)a->udp.bytes_sent, (unsigned long long)a->udp.bytes_received);
    fclose(f);
    rename(tmp, a->path_json);
}

static void write_ready(const struct app *a)
{
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s.tmp", a->o.ready);
    FILE *f = fopen(tmp, "w");
    if (!f) die("cannot write ready file %s", a->o.ready);
    fprintf(f, "{\"port\": %u, \"pid\": %ld, \"implementation\": \"c\"}", a->udp.port, (long)getpid());
    fclose(f);
    if (rename(tmp, a->o.ready) != 0) die("cannot write ready file %s", a->o.ready);
}

int main(int argc, char **argv)
{
    static struct app app;
    struct app *a = &app;
    a->o = parse_args(argc, argv);
    a->v = vehicle_find(a->o.vehicle);
    if (!a->v) die("unknown vehicle '%s': choose 3dof or 6dof (built from sim_plant/vehicles/ TOML files)", a->o.vehicle);
    struct loop_cfg cfg = {.update_factor = a->o.update_factor ? a->o.update_factor : a->v->update_factor,
                           .link_timeout_s = a->o.link_timeout, .hold_periods = a->o.hold_periods,
                           .safe = a->o.safe, .health_every = 10};
    if (loop_init(&a->loop, a->v, &cfg) != 0) {
        fprintf(stderr, "tfr_fw: error: update factor %d does not fit a request for %s\n", cfg.update_factor,
                a->v->name);
        return 2;
    }
    char err[512];
    uint8_t key[32];
    if (a->o.key) {
        if (keyfile_load(a->o.key, key, err, sizeof err) != 0) die("%s", err);
    } else {
        char pass[72];
        int n = keyfile_load_passphrase(a->o.passphrase, pass, sizeof pass, err, sizeof err);
        if (n < 0) die("%s", err);
        mav_link_key_from_passphrase(pass, (size_t)n, key);
        memset(pass, 0, sizeof pass);
    }
    mav_link_init(&a->ml, key, SAT_LINK_ID, SAT_SYSID, SAT_COMPID);
    if (a->o.signing_epoch > 0) a->ml.epoch_offset = (uint64_t)llround((a->o.signing_epoch - 1420070400.0) * 1e5);
    memset(key, 0, sizeof key);
    can_rx_init(&a->crx);
    a->crx.n_gyro = a->v->n_gyro; /* SENS_RATE frames per period (vehicle TOML) */
    struct sigaction sa = {0};
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    if (a->o.out) {
        if (mkdirs(a->o.out) != 0) die("cannot create output folder %s", a->o.out);
        snprintf(a->path_json, sizeof a->path_json, "%s/satellite.json", a->o.out);
        a->events = open_out(a, "satellite_events.jsonl", "w");
        a->tlog = open_out(a, "satellite.tlog", "ab");
    }
    if (hal_can_open(&a->can, a->o.can, 5.0, err, sizeof err) != 0) die("%s", err);
    if (hal_link_open(&a->udp, &a->o.mav_spec, err, sizeof err) != 0) die("%s", err);
    a->ml.stream = a->udp.stream;
    if (a->o.ready) write_ready(a);
    char conn[320];
    conn_format(&a->o.mav_spec, conn, sizeof conn);
    fprintf(stderr, "tfr_fw: %s, CAN %s, MAVLink %s (local port %u, signed), c = %d, safe mode %s\n", a->v->name,
            a->o.can, conn, a->udp.port, cfg.update_factor, safe_mode_kind_name(a->o.safe));
    a->last_can_rx = mono_s();
    int rc = 0;
    bool can_up = true;
    while (!stop_flag) {
        struct pollfd p[2] = {{can_up ? a->can.fd : -1, (short)(POLLIN | (a->can.tx_len ? POLLOUT : 0)), 0},
                              {a->udp.fd, (short)(POLLIN | (a->udp.tx_len ? POLLOUT : 0)), 0}};
        int pr = poll(p, 2, 200);
        if (pr < 0) {
            if (errno == EINTR) continue;
            fprintf(stderr, "tfr_fw: poll: %s\n", strerror(errno));
            rc = 1;
            break;
        }
        if (p[1].revents & POLLOUT) hal_link_flush(&a->udp);
        if (p[1].revents & POLLIN) drain_udp(a);
        if (p[0].revents & POLLOUT) hal_can_flush(&a->can);
        if (p[0].revents & (POLLIN | POLLHUP | POLLERR)) {
            int n = hal_can_read(&a->can, on_can_item, a);
            if (n < 0) { /* like the twin: stay up (counting ground frames) until SIGTERM or --idle-exit */
                fprintf(stderr, "tfr_fw: plant closed the CAN pty; waiting for SIGTERM (or %g s idle)\n",
                        a->o.idle_exit);
                can_up = false;
                continue;
            }
            if (n > 0) a->last_can_rx = mono_s();
        }
        if (mono_s() - a->last_can_rx > a->o.idle_exit) {
            fprintf(stderr, "tfr_fw: plant silent for %g s, exiting\n", a->o.idle_exit);
            break;
        }
    }
    if (stop_flag) fprintf(stderr, "tfr_fw: signal %d, exiting\n", (int)stop_flag);
    write_summary(a);
    hal_can_close(&a->can);
    hal_link_close(&a->udp);
    if (a->events) fclose(a->events);
    if (a->tlog) fclose(a->tlog);
    return rc;
}
