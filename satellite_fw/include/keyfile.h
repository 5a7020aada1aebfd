/**
 * @file keyfile.h
 * @brief The MAVLink signing key file (protocol.mavlink.write_key_file): 64 hex characters
 *        (surrounding whitespace allowed), mode 0600 (refused if group/others have any access).
 */
#ifndef TFR_KEYFILE_H
#define TFR_KEYFILE_H

#include <stddef.h>
#include <stdint.h>

/** Parse 64 hex chars (whitespace around allowed) from text[len] into key[32]. 0 or -TFR_EINVAL. */
int keyfile_parse_hex(const char *text, size_t len, uint8_t key[32]);

/**
 * Load path into key[32]. Returns 0, -TFR_ENOENT (cannot read), -TFR_EPERM (accessible by
 * group/others), -TFR_EINVAL (not 64 hex chars); err[cap] gets a one-line reason.
 */
int keyfile_load(const char *path, uint8_t key[32], char *err, size_t cap);

/**
 * Load a passphrase file (protocol.mavlink.load_passphrase_file): mode 0600, exactly one line of
 * 1..64 printable ASCII characters without spaces (MAVProxy takes the passphrase as one word).
 * pass[cap_pass >= 65] receives it NUL-terminated; returns its length, or -TFR_ENOENT / -TFR_EPERM /
 * -TFR_EINVAL with err[cap] set. Derive the key with mav_link_key_from_passphrase.
 */
int keyfile_load_passphrase(const char *path, char *pass, size_t cap_pass, char *err, size_t cap);

#endif
