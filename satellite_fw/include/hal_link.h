/**
 * @file hal_link.h
 * @brief HAL: the MAVLink link of the firmware, opened from a connection string (conn_str.h):
 *        UDP (udpin: bind HOST:PORT and answer the last sender; udpout: ephemeral port on the
 *        loopback or any interface, fixed peer) or a serial device (raw 8N1 at BAUD, termios).
 *
 * Nothing blocks. UDP drops a datagram the socket cannot take; serial queues bytes in a fixed
 * transmit buffer flushed when the fd is writable and drops (counts) a frame that does not fit,
 * so a radio that stops reading never stalls the control loop.
 */
#ifndef TFR_HAL_LINK_H
#define TFR_HAL_LINK_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

#include "conn_str.h"

#define HAL_LINK_TX_CAP 8192

struct hal_link {
    enum conn_kind kind;
    int fd;
    bool stream;               /**< serial: a byte stream (frames may span reads) */
    uint16_t port;             /**< UDP: our local port */
    uint8_t peer_ip[4];
    uint16_t peer_port;        /**< UDP: 0 until a udpin peer spoke */
    uint8_t tx[HAL_LINK_TX_CAP];
    size_t tx_len;
    uint32_t sent, send_errors;
    uint64_t bytes_sent, bytes_received;
};

/** Open; 0, or -TFR_EINVAL (kind not supported here), -TFR_ENOENT / -TFR_EIO with err[cap] set. */
int hal_link_open(struct hal_link *l, const struct conn_spec *c, char *err, size_t cap);
/** Send one frame (never blocks). 0, or -TFR_EAGAIN (dropped, counted). */
int hal_link_send(struct hal_link *l, const uint8_t *buf, size_t len);
/** Serial: write what the fd takes now. Returns bytes still queued. */
int hal_link_flush(struct hal_link *l);
/** Bytes available now into buf[cap] (a datagram for UDP): count, -TFR_EAGAIN if none, -TFR_EIO. */
ssize_t hal_link_recv(struct hal_link *l, uint8_t *buf, size_t cap);
void hal_link_close(struct hal_link *l);

/* Per-kind back ends (hal_udp.c, hal_serial.c). */
int hal_link_udp_open(struct hal_link *l, const struct conn_spec *c, char *err, size_t cap);
int hal_link_serial_open(struct hal_link *l, const struct conn_spec *c, char *err, size_t cap);
int hal_link_udp_send(struct hal_link *l, const uint8_t *buf, size_t len);
ssize_t hal_link_udp_recv(struct hal_link *l, uint8_t *buf, size_t cap);
int hal_link_serial_send(struct hal_link *l, const uint8_t *buf, size_t len);
int hal_link_serial_flush(struct hal_link *l);
ssize_t hal_link_serial_recv(struct hal_link *l, uint8_t *buf, size_t cap);

#endif
