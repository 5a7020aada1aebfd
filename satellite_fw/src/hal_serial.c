/* HAL: the MAVLink link over a serial device (radio modem, USB-serial, pty), raw 8N1 at the
 * requested baud, no flow control, non-blocking (hal_link.h). */
#define _DEFAULT_SOURCE /* cfmakeraw, B230400.. */
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#include "hal_link.h"
#include "tfr_err.h"

static speed_t speed_of(uint32_t baud)
{
    switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
    case 460800: return B460800;
    case 921600: return B921600;
    default: return B0;
    }
}

int hal_link_serial_open(struct hal_link *l, const struct conn_spec *c, char *err, size_t cap)
{
    speed_t sp = speed_of(c->baud);
    if (sp == B0) {
        snprintf(err, cap, "serial:%s: unsupported baud %u", c->device, (unsigned)c->baud);
        return -TFR_EINVAL;
    }
    l->fd = open(c->device, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (l->fd < 0) {
        snprintf(err, cap, "cannot open serial device %s: %s", c->device, strerror(errno));
        return -TFR_ENOENT;
    }
    struct termios tio;
    if (tcgetattr(l->fd, &tio) != 0) {
        snprintf(err, cap, "%s is not a serial device: %s", c->device, strerror(errno));
        close(l->fd);
        l->fd = -1;
        return -TFR_EIO;
    }
    cfmakeraw(&tio);                          /* 8 data bits, no parity, no echo, no line discipline */
    tio.c_cflag &= ~(tcflag_t)(CSTOPB | CRTSCTS);
    tio.c_cflag |= CLOCAL | CREAD;
    tio.c_cc[VMIN] = 0;
    tio.c_cc[VTIME] = 0;
    cfsetispeed(&tio, sp);
    cfsetospeed(&tio, sp);
    if (tcsetattr(l->fd, TCSANOW, &tio) != 0) {
        snprintf(err, cap, "cannot configure %s at %u baud: %s", c->device, (unsigned)c->baud, strerror(errno));
        close(l->fd);
        l->fd = -1;
        return -TFR_EIO;
    }
    l->stream = true;
    return 0;
}

int hal_link_serial_flush(struct hal_link *l)
{
    while (l->tx_len > 0) {
        ssize_t w = write(l->fd, l->tx, l->tx_len);
        if (w <= 0) break; /* EAGAIN: the line is busy; EIO: the other end is gone (bytes stay queued) */
        memmove(l->tx, l->tx + w, l->tx_len - (size_t)w);
        l->tx_len -= (size_t)w;
    }
    return (int)l->tx_len;
}

int hal_link_serial_send(struct hal_link *l, const uint8_t *buf, size_t len)
{
    if (l->tx_len + len > sizeof l->tx) {
        l->send_errors++;
        return -TFR_EAGAIN;
    }
    memcpy(l->tx + l->tx_len, buf, len);
    l->tx_len += len;
    l->sent++;
    l->bytes_sent += len;
    hal_link_serial_flush(l);
    return 0;
}

ssize_t hal_link_serial_recv(struct hal_link *l, uint8_t *buf, size_t cap)
{
    ssize_t n = read(l->fd, buf, cap);
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR || errno == EIO) return -TFR_EAGAIN;
        return -TFR_EIO;
    }
    if (n == 0) return -TFR_EAGAIN;
    l->bytes_received += (uint64_t)n;
    return n;
}
