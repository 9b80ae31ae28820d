/* The node's own datagrams on the udp_multicast bus (udp_echo.h). */
#define _DEFAULT_SOURCE
#include "udp_echo.h"

#include <arpa/inet.h>
#include <ifaddrs.h>
#include <netinet/in.h>
#include <string.h>

bool ss_udp_locals_add(ss_udp_locals_t *locals, sa_family_t family, const void *addr)
{
    if (locals->n >= SS_UDP_MAX_LOCAL_ADDRS || (family != AF_INET && family != AF_INET6)) {
        return false;
    }
    memset(locals->addr[locals->n], 0, sizeof locals->addr[0]);
    memcpy(locals->addr[locals->n], addr, family == AF_INET ? 4u : 16u);
    locals->family[locals->n] = family;
    locals->n++;
    return true;
}

bool ss_udp_locals_read(ss_udp_locals_t *locals)
{
    locals->n = 0;
    struct ifaddrs *list = NULL;
    if (getifaddrs(&list) != 0) {
        return false;
    }
    for (const struct ifaddrs *i = list; i != NULL; i = i->ifa_next) {
        if (i->ifa_addr == NULL) {
            continue;
        }
        if (i->ifa_addr->sa_family == AF_INET) {
            const struct sockaddr_in *a = (const struct sockaddr_in *)(const void *)i->ifa_addr;
            (void)ss_udp_locals_add(locals, AF_INET, &a->sin_addr);
        } else if (i->ifa_addr->sa_family == AF_INET6) {
            const struct sockaddr_in6 *a = (const struct sockaddr_in6 *)(const void *)i->ifa_addr;
            (void)ss_udp_locals_add(locals, AF_INET6, &a->sin6_addr);
        }
    }
    freeifaddrs(list);
    return true;
}

bool ss_udp_is_own_echo(const struct sockaddr *from, uint16_t tx_port,
                        const ss_udp_locals_t *locals)
{
    const void *addr;
    uint16_t port;
    size_t len;
    if (from->sa_family == AF_INET) {
        const struct sockaddr_in *a = (const struct sockaddr_in *)(const void *)from;
        addr = &a->sin_addr;
        port = ntohs(a->sin_port);
        len = 4u;
    } else if (from->sa_family == AF_INET6) {
        const struct sockaddr_in6 *a = (const struct sockaddr_in6 *)(const void *)from;
        addr = &a->sin6_addr;
        port = ntohs(a->sin6_port);
        len = 16u;
    } else {
        return false;
    }
    if (port != tx_port) {
        return false;
    }
    for (unsigned k = 0; k < locals->n; k++) {
        if (locals->family[k] == from->sa_family && memcmp(locals->addr[k], addr, len) == 0) {
            return true;
        }
    }
    return false;
}
