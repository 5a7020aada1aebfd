/* Connection strings (conn_str.h) and the passphrase key (mav_link_key_from_passphrase). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "conn_str.h"
#include "mav_link.h"
#include "tfr_err.h"

static void test_good_strings_round_trip(void **state)
{
    (void)state;
    static const char *const good[][2] = {
        {"udpin:127.0.0.1:14550", "udpin:127.0.0.1:14550"}, {"udp:127.0.0.1:0", "udpin:127.0.0.1:0"},
        {"udpout:localhost:14550", "udpout:127.0.0.1:14550"}, {"tcpin:127.0.0.1:5760", "tcpin:127.0.0.1:5760"},
        {"tcp:10.0.0.2:5760", "tcp:10.0.0.2:5760"}, {"serial:/dev/ttyUSB0:57600", "serial:/dev/ttyUSB0:57600"},
        {"SERIAL:/dev/serial/by-id/usb-FTDI:a:115200", "serial:/dev/serial/by-id/usb-FTDI:a:115200"}};
    for (size_t i = 0; i < sizeof good / sizeof good[0]; i++) {
        struct conn_spec c;
        char err[512], back[320];
        assert_int_equal(conn_parse(good[i][0], &c, err, sizeof err), 0);
        conn_format(&c, back, sizeof back);
        assert_string_equal(back, good[i][1]);
    }
}

static void test_bad_strings_name_the_problem(void **state)
{
    (void)state;
    static const char *const bad[][2] = {
        {"14550", "expected KIND"}, {"udpfoo:127.0.0.1:1", "unknown kind"}, {"udpin:127.0.0.1", "HOST:PORT"},
        {"udpin:127.0.0.256:1", "IPv4"}, {"udpin:example.org:1", "IPv4"}, {"udpin:127.0.0.1:65536", "0..65535"},
        {"udpout:127.0.0.1:0", "peer's port"}, {"serial:/dev/ttyUSB0:57601", "baud"},
        {"serial:/dev/ttyUSB0", "DEVICE:BAUD"}, {"serial::57600", "DEVICE:BAUD"}};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        struct conn_spec c;
        char err[512];
        assert_int_equal(conn_parse(bad[i][0], &c, err, sizeof err), -TFR_EINVAL);
        assert_non_null(strstr(err, bad[i][1]));
        assert_non_null(strstr(err, "allowed: udpin:HOST:PORT"));
    }
}

/* FIPS 180-2 appendix B.1: SHA-256("abc"). */
static void test_passphrase_key_is_sha256(void **state)
{
    (void)state;
    static const uint8_t abc[32] = {0xba, 0x78, 0x16, 0xbf, 0x8f, 0x01, 0xcf, 0xea, 0x41, 0x41, 0x40,
                                    0xde, 0x5d, 0xae, 0x22, 0x23, 0xb0, 0x03, 0x61, 0xa3, 0x96, 0x17,
                                    0x7a, 0x9c, 0xb4, 0x10, 0xff, 0x61, 0xf2, 0x00, 0x15, 0xad};
    uint8_t key[32];
    mav_link_key_from_passphrase("abc", 3, key);
    assert_memory_equal(key, abc, 32);
}

int main(void)
{
    const struct CMUnitTest tests[] = {cmocka_unit_test(test_good_strings_round_trip),
                                       cmocka_unit_test(test_bad_strings_name_the_problem),
                                       cmocka_unit_test(test_passphrase_key_is_sha256)};
    return cmocka_run_group_tests(tests, NULL, NULL);
}
