/* HAL: the MAVLink link, dispatching to the UDP or serial back end (hal_link.h). */
#include "hal_link.h"

#include <stdio.h>
#include <string.h>
#include <unistd.h>

#include "tfr_err.h"


int hal_link_open(struct hal_link *l, const struct conn_spec *c, char *err, size_t cap)
{
    memset(l, 0, sizeof *l);
    l->fd = -1;
    l->kind = c->kind;
    switch (c->kind) {
    case CONN_UDPIN:
    case CONN_UDPOUT: return hal_link_udp_open(l, c, err, cap);
    case CONN_SERIAL: return hal_link_serial_open(l, c, err, cap);
    default:
        snprintf(err, cap, "the firmware speaks MAVLink over udpin:, udpout: or serial: (not tcp)");
        return -TFR_EINVAL;
    }
}

int hal_link_send(struct hal_link *l, const uint8_t *buf, size_t len)
{
    return l->stream ? hal_link_serial_send(l, buf, len) : hal_link_udp_send(l, buf, len);
}

int hal_link_flush(struct hal_link *l) { return l->stream ? hal_link_serial_flush(l) : 0; }

ssize_t hal_link_recv(struct hal_link *l, uint8_t *buf, size_t cap)
{
    return l->stream ? hal_link_serial_recv(l, buf, cap) : hal_link_udp_recv(l, buf, cap);
}

void hal_link_close(struct hal_link *l)
{
    if (l->fd >= 0) {
        if (l->stream) hal_link_serial_flush(l);
        close(l->fd);
    }
    l->fd = -1;
}
