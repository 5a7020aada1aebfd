/* Signing key file (keyfile.h). */
#include "keyfile.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "tfr_err.h"

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int is_space(char c) { return c == ' ' || c == '\n' || c == '\r' || c == '\t'; }

int keyfile_parse_hex(const char *text, size_t len, uint8_t key[32])
{
    size_t a = 0, b = len;
    while (a < b && is_space(text[a])) a++;
    while (b > a && is_space(text[b - 1])) b--;
    if (b - a != 64) return -TFR_EINVAL;
    for (size_t i = 0; i < 32; i++) {
        int hi = hexval(text[a + 2 * i]), lo = hexval(text[a + 2 * i + 1]);
        if (hi < 0 || lo < 0) return -TFR_EINVAL;
        key[i] = (uint8_t)(hi << 4 | lo);
    }
    return 0;
}

int keyfile_load(const char *path, uint8_t key[32], char *err, size_t cap)
{
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        snprintf(err, cap, "cannot read signing key file %s: %s", path, strerror(errno));
        return -TFR_ENOENT;
    }
    struct stat st;
    char text[257];
    ssize_t n = -1;
    if (fstat(fd, &st) == 0) n = read(fd, text, sizeof text - 1);
    close(fd);
    if (n < 0) {
        snprintf(err, cap, "cannot read signing key file %s", path);
        return -TFR_ENOENT;
    }
    if (st.st_mode & 077) {
        snprintf(err, cap, "signing key file %s is accessible by group/others (mode %o); chmod 600", path,
                 (unsigned)(st.st_mode & 0777));
        return -TFR_EPERM;
    }
    if (keyfile_parse_hex(text, (size_t)n, key) != 0) {
        snprintf(err, cap, "signing key file %s must hold 64 hex characters", path);
        return -TFR_EINVAL;
    }
    return 0;
}

int keyfile_load_passphrase(const char *path, char *pass, size_t cap_pass, char *err, size_t cap)
{
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        snprintf(err, cap, "cannot read signing passphrase file %s: %s", path, strerror(errno));
        return -TFR_ENOENT;
    }
    struct stat st;
    char text[258];
    ssize_t n = -1;
    if (fstat(fd, &st) == 0) n = read(fd, text, sizeof text - 1);
    close(fd);
    if (n < 0) {
        snprintf(err, cap, "cannot read signing passphrase file %s", path);
        return -TFR_ENOENT;
    }
    if (st.st_mode & 077) {
        snprintf(err, cap, "signing passphrase file %s is accessible by group/others (mode %o); chmod 600", path,
                 (unsigned)(st.st_mode & 0777));
        return -TFR_EPERM;
    }
    size_t len = (size_t)n;
    if (len > 0 && text[len - 1] == '\n') len--;
    if (len > 0 && text[len - 1] == '\r') len--;
    int ok = len >= 1 && len <= 64 && len < cap_pass;
    for (size_t i = 0; ok && i < len; i++) ok = text[i] >= 33 && text[i] <= 126;
    if (!ok) {
        snprintf(err, cap, "%s: signing passphrase must be one line of printable ASCII without spaces, "
                 "1..64 characters (MAVProxy takes one word)", path);
        return -TFR_EINVAL;
    }
    memcpy(pass, text, len);
    pass[len] = 0;
    return (int)len;
}
