/* MAVLink connection strings (conn_str.h), the C twin of protocol/connection.py parse_connection. */
#include "conn_str.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "tfr_err.h"

const char conn_grammar[] = "udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, tcp:HOST:PORT or serial:DEVICE:BAUD";

static const uint32_t bauds[] = {9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600};

static int fail(const char *text, const char *why, char *err, size_t cap)
{
    snprintf(err, cap, "bad connection string '%s': %s; allowed: %s", text, why, conn_grammar);
    return -TFR_EINVAL;
}

/* Digits only, value <= max; -1 otherwise. */
static long parse_uint(const char *s, size_t n, long max)
{
    if (n == 0 || n > 9) return -1;
    long v = 0;
    for (size_t i = 0; i < n; i++) {
        if (s[i] < '0' || s[i] > '9') return -1;
        v = v * 10 + (s[i] - '0');
    }
    return v <= max ? v : -1;
}

static int parse_ipv4(const char *s, size_t n, uint8_t ip[4])
{
    if (n == 9 && strncasecmp(s, "localhost", 9) == 0) {
        ip[0] = 127, ip[1] = 0, ip[2] = 0, ip[3] = 1;
        return 0;
    }
    size_t a = 0;
    for (int part = 0; part < 4; part++) {
        size_t b = a;
        while (b < n && s[b] != '.') b++;
        long v = parse_uint(s + a, b - a, 255);
        if (v < 0 || b - a > 3 || (part < 3 && b >= n) || (part == 3 && b != n)) return -1;
        ip[part] = (uint8_t)v;
        a = b + 1;
    }
    return 0;
}

int conn_parse(const char *text, struct conn_spec *out, char *err, size_t cap)
{
    memset(out, 0, sizeof *out);
    const char *colon = strchr(text, ':');
    if (!colon) return fail(text, "expected KIND:...", err, cap);
    size_t klen = (size_t)(colon - text);
    static const struct { const char *name; enum conn_kind kind; } kinds[] = {
        {"udpin", CONN_UDPIN}, {"udp", CONN_UDPIN}, {"udpout", CONN_UDPOUT}, {"tcpin", CONN_TCPIN},
        {"tcp", CONN_TCP}, {"serial", CONN_SERIAL}};
    int found = 0;
    for (size_t i = 0; i < sizeof kinds / sizeof kinds[0]; i++)
        if (strlen(kinds[i].name) == klen && strncasecmp(text, kinds[i].name, klen) == 0) {
            out->kind = kinds[i].kind;
            found = 1;
        }
    if (!found) return fail(text, "unknown kind", err, cap);
    const char *rest = colon + 1, *last = strrchr(rest, ':');
    if (!last || last == rest)
        return fail(text, out->kind == CONN_SERIAL ? "serial needs DEVICE:BAUD" : "needs HOST:PORT", err, cap);
    size_t vlen = strlen(last + 1);
    if (out->kind == CONN_SERIAL) {
        long b = parse_uint(last + 1, vlen, 10000000);
        int ok = 0;
        for (size_t i = 0; i < sizeof bauds / sizeof bauds[0]; i++) ok |= b == (long)bauds[i];
        if (!ok) return fail(text, "baud is not one of 9600 19200 38400 57600 115200 230400 460800 921600", err, cap);
        size_t dlen = (size_t)(last - rest);
        if (dlen >= sizeof out->device) return fail(text, "device path too long", err, cap);
        memcpy(out->device, rest, dlen);
        out->baud = (uint32_t)b;
        return 0;
    }
    if (parse_ipv4(rest, (size_t)(last - rest), out->ip) != 0) return fail(text, "host is not an IPv4 address", err, cap);
    long p = parse_uint(last + 1, vlen, 65535);
    if (p < 0) return fail(text, "port is not in 0..65535", err, cap);
    if (p == 0 && (out->kind == CONN_UDPOUT || out->kind == CONN_TCP))
        return fail(text, "udpout / tcp need the peer's port (1..65535)", err, cap);
    out->port = (uint16_t)p;
    return 0;
}

int conn_format(const struct conn_spec *c, char *buf, size_t cap)
{
    static const char *const names[] = {"udpin", "udpout", "tcpin", "tcp", "serial"};
    if (c->kind == CONN_SERIAL) return snprintf(buf, cap, "serial:%s:%u", c->device, (unsigned)c->baud);
    return snprintf(buf, cap, "%s:%u.%u.%u.%u:%u", names[c->kind], c->ip[0], c->ip[1], c->ip[2], c->ip[3],
                    (unsigned)c->port);
}
