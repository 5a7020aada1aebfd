/**
 * @file conn_str.h
 * @brief MAVLink connection strings as MAVProxy / pymavlink write them (protocol/connection.py):
 *        udpin:HOST:PORT (alias udp:), udpout:HOST:PORT, tcpin:HOST:PORT, tcp:HOST:PORT,
 *        serial:DEVICE:BAUD. Pure parsing, no I/O. The firmware opens udpin, udpout and serial.
 */
#ifndef TFR_CONN_STR_H
#define TFR_CONN_STR_H

#include <stddef.h>
#include <stdint.h>

enum conn_kind { CONN_UDPIN, CONN_UDPOUT, CONN_TCPIN, CONN_TCP, CONN_SERIAL };

struct conn_spec {
    enum conn_kind kind;
    uint8_t ip[4];     /**< IPv4 address (udp / tcp); "localhost" = 127.0.0.1 */
    uint16_t port;     /**< 0 allowed for udpin / tcpin only (any free port) */
    char device[256];  /**< serial device path */
    uint32_t baud;     /**< one of 9600 19200 38400 57600 115200 230400 460800 921600 */
};

/** Grammar text for error messages. */
extern const char conn_grammar[];

/**
 * Parse text into *out. Returns 0, or -TFR_EINVAL with err[cap] set to one line naming what is
 * wrong and what is allowed.
 */
int conn_parse(const char *text, struct conn_spec *out, char *err, size_t cap);

/** Canonical text of a spec ("serial:/dev/ttyUSB0:57600"); returns snprintf's result. */
int conn_format(const struct conn_spec *c, char *buf, size_t cap);

#endif
