/* HAL: the MAVLink link over UDP, non-blocking (hal_link.h): udpin binds HOST:PORT and answers the
 * last sender, udpout sends to HOST:PORT from an ephemeral port (on 127.0.0.1 if HOST is loopback). */
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "hal_link.h"
#include "tfr_err.h"

static uint32_t ip_be(const uint8_t ip[4])
{
    return htonl((uint32_t)ip[0] << 24 | (uint32_t)ip[1] << 16 | (uint32_t)ip[2] << 8 | ip[3]);
}

int hal_link_udp_open(struct hal_link *l, const struct conn_spec *c, char *err, size_t cap)
{
    l->fd = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (l->fd < 0) {
        snprintf(err, cap, "cannot create a UDP socket: %s", strerror(errno));
        return -TFR_EIO;
    }
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    if (c->kind == CONN_UDPIN) {
        a.sin_addr.s_addr = ip_be(c->ip);
        a.sin_port = htons(c->port);
    } else {
        memcpy(l->peer_ip, c->ip, 4);
        l->peer_port = c->port;
        a.sin_addr.s_addr = c->ip[0] == 127 ? htonl(INADDR_LOOPBACK) : htonl(INADDR_ANY);
        a.sin_port = 0;
    }
    socklen_t len = sizeof a;
    if (bind(l->fd, (struct sockaddr *)&a, sizeof a) != 0 || getsockname(l->fd, (struct sockaddr *)&a, &len) != 0) {
        char what[320];
        conn_format(c, what, sizeof what);
        snprintf(err, cap, "%s: cannot bind UDP: %s", what, strerror(errno));
        close(l->fd);
        l->fd = -1;
        return -TFR_EIO;
    }
    l->port = ntohs(a.sin_port);
    return 0;
}

int hal_link_udp_send(struct hal_link *l, const uint8_t *buf, size_t len)
{
    if (l->peer_port == 0) { /* udpin before anyone spoke: nowhere to send */
        l->send_errors++;
        return -TFR_EAGAIN;
    }
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = ip_be(l->peer_ip);
    a.sin_port = htons(l->peer_port);
    if (sendto(l->fd, buf, len, 0, (struct sockaddr *)&a, sizeof a) < 0) {
        l->send_errors++; /* dropped like a radio would; never blocks the loop */
        return -TFR_EAGAIN;
    }
    l->sent++;
    l->bytes_sent += len;
    return 0;
}

ssize_t hal_link_udp_recv(struct hal_link *l, uint8_t *buf, size_t cap)
{
    struct sockaddr_in from;
    socklen_t flen = sizeof from;
    ssize_t n = recvfrom(l->fd, buf, cap, 0, (struct sockaddr *)&from, &flen);
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR || errno == ECONNREFUSED) return -TFR_EAGAIN;
        return -TFR_EIO;
    }
    if (l->kind == CONN_UDPIN) { /* answer the last sender, as pymavlink's udpin */
        uint32_t ip = ntohl(from.sin_addr.s_addr);
        l->peer_ip[0] = (uint8_t)(ip >> 24), l->peer_ip[1] = (uint8_t)(ip >> 16);
        l->peer_ip[2] = (uint8_t)(ip >> 8), l->peer_ip[3] = (uint8_t)ip;
        l->peer_port = ntohs(from.sin_port);
    }
    l->bytes_received += (uint64_t)n;
    return n;
}
