/* Recognising the node's own datagrams on the udp_multicast bus.
 *
 * Multicast loopback delivers every datagram to every member on the host, the sender included. A
 * datagram is the node's own echo only when it comes from the node's sending port AND from one of
 * this host's addresses: another host may well send from the same port number. */
#ifndef SS_UDP_ECHO_H
#define SS_UDP_ECHO_H

#include <stdbool.h>
#include <stdint.h>
#include <sys/socket.h>

#define SS_UDP_MAX_LOCAL_ADDRS 32u

/* This host's IPv4 and IPv6 addresses (loopback included), 16 bytes each (IPv4 in the first 4). */
typedef struct {
    uint8_t addr[SS_UDP_MAX_LOCAL_ADDRS][16];
    sa_family_t family[SS_UDP_MAX_LOCAL_ADDRS];
    unsigned n;
} ss_udp_locals_t;

/* Fill `locals` from getifaddrs(); false when it fails (then nothing is taken for an echo). */
bool ss_udp_locals_read(ss_udp_locals_t *locals);

/* Add one address (AF_INET: 4 bytes, AF_INET6: 16); false when full or the family is neither. */
bool ss_udp_locals_add(ss_udp_locals_t *locals, sa_family_t family, const void *addr);

/* true: `from` (a sockaddr_in or sockaddr_in6) is this node's own datagram: its port is tx_port
 * and its address one of `locals`. */
bool ss_udp_is_own_echo(const struct sockaddr *from, uint16_t tx_port,
                        const ss_udp_locals_t *locals);

#endif /* SS_UDP_ECHO_H */
