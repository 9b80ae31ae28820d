/* The udp_multicast echo filter: a datagram is the node's own only from its sending port AND
 * one of this host's addresses; another host sending from the same port number gets through. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <cmocka.h>

#include <arpa/inet.h>
#include <netinet/in.h>

#include "udp_echo.h"

static struct sockaddr_in v4(const char *ip, uint16_t port)
{
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    assert_int_equal(inet_pton(AF_INET, ip, &a.sin_addr), 1);
    return a;
}

static struct sockaddr_in6 v6(const char *ip, uint16_t port)
{
    struct sockaddr_in6 a;
    memset(&a, 0, sizeof a);
    a.sin6_family = AF_INET6;
    a.sin6_port = htons(port);
    assert_int_equal(inet_pton(AF_INET6, ip, &a.sin6_addr), 1);
    return a;
}

static void test_port_and_address_both_needed(void **state)
{
    (void)state;
    ss_udp_locals_t locals = {0};
    const struct sockaddr_in6 me = v6("fe80::1", 0);
    const struct sockaddr_in me4 = v4("10.0.0.5", 0);
    assert_true(ss_udp_locals_add(&locals, AF_INET6, &me.sin6_addr));
    assert_true(ss_udp_locals_add(&locals, AF_INET, &me4.sin_addr));

    struct sockaddr_in6 own = v6("fe80::1", 40000);
    struct sockaddr_in6 other_host = v6("fe80::2", 40000);
    struct sockaddr_in6 other_port = v6("fe80::1", 40001);
    assert_true(ss_udp_is_own_echo((struct sockaddr *)&own, 40000, &locals));
    assert_false(ss_udp_is_own_echo((struct sockaddr *)&other_host, 40000, &locals));
    assert_false(ss_udp_is_own_echo((struct sockaddr *)&other_port, 40000, &locals));

    struct sockaddr_in own4 = v4("10.0.0.5", 40000);
    struct sockaddr_in other4 = v4("10.0.0.6", 40000);
    assert_true(ss_udp_is_own_echo((struct sockaddr *)&own4, 40000, &locals));
    assert_false(ss_udp_is_own_echo((struct sockaddr *)&other4, 40000, &locals));
    /* the same 4 bytes in an IPv6 address are another address */
    struct sockaddr_in6 mapped = v6("a00:5::", 40000);
    assert_false(ss_udp_is_own_echo((struct sockaddr *)&mapped, 40000, &locals));
}

static void test_no_locals_no_echo_and_the_list_is_bounded(void **state)
{
    (void)state;
    ss_udp_locals_t locals = {0};
    struct sockaddr_in6 own = v6("::1", 40000);
    assert_false(ss_udp_is_own_echo((struct sockaddr *)&own, 40000, &locals));
    for (unsigned k = 0; k < SS_UDP_MAX_LOCAL_ADDRS; k++) {
        assert_true(ss_udp_locals_add(&locals, AF_INET6, &own.sin6_addr));
    }
    assert_false(ss_udp_locals_add(&locals, AF_INET6, &own.sin6_addr));
    assert_false(ss_udp_locals_add(&locals, AF_UNIX, &own.sin6_addr));
    struct sockaddr un = {.sa_family = AF_UNIX};
    assert_false(ss_udp_is_own_echo(&un, 40000, &locals));
}

static void test_this_hosts_loopback_is_listed(void **state)
{
    (void)state;
    ss_udp_locals_t locals;
    assert_true(ss_udp_locals_read(&locals));
    struct sockaddr_in lo = v4("127.0.0.1", 5);
    assert_true(ss_udp_is_own_echo((struct sockaddr *)&lo, 5, &locals));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_port_and_address_both_needed),
        cmocka_unit_test(test_no_locals_no_echo_and_the_list_is_bounded),
        cmocka_unit_test(test_this_hosts_loopback_is_listed),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
