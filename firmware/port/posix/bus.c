/* Transport factory: spec string -> implementation (ss_posix_bus.h). */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "ss_posix_bus.h"

/* getsockopt(SOL_SOCKET, SO_MEMINFO) (Linux >= 4.6): nine u32, the last the socket's drop count
 * (SK_MEMINFO_DROPS, what SO_RXQ_OVFL would report per datagram), for UDP and CAN_RAW alike. */
#ifndef SO_MEMINFO
#define SO_MEMINFO 55
#endif
enum { MEMINFO_FIELDS = 9, MEMINFO_DROPS = 8 };

bool ss_bus_send(ss_bus_t *bus, const ss_can_frame_t *frame)
{
    bool took = bus->ops->send(bus, frame);
    if (took) {
        bus->tx_frames++;
    }
    return took;
}

bool ss_bus_kernel_drops(const ss_bus_t *bus, uint32_t *dropped)
{
    uint32_t info[MEMINFO_FIELDS] = {0};
    socklen_t len = sizeof info;
    *dropped = 0;
    if (bus->rx_fd < 0 || getsockopt(bus->rx_fd, SOL_SOCKET, SO_MEMINFO, info, &len) != 0 ||
        len < sizeof info) {
        return false;
    }
    *dropped = info[MEMINFO_DROPS];
    return true;
}

const char *ss_bus_default_spec(void)
{
    return access("/sys/class/net/vcan0", F_OK) == 0 ? "socketcan:vcan0" : "udp_multicast";
}

bool ss_bus_open(ss_bus_t *bus, const char *spec, char *err, size_t err_len)
{
    static const char sc[] = "socketcan:", udp[] = "udp_multicast";
    memset(bus, 0, sizeof *bus);
    bus->rx_fd = bus->tx_fd = -1;
    if (strncmp(spec, sc, sizeof sc - 1u) == 0 && spec[sizeof sc - 1u] != '\0') {
        return ss_bus_open_socketcan(bus, spec + sizeof sc - 1u, err, err_len);
    }
    if (strncmp(spec, udp, sizeof udp - 1u) == 0) {
        const char *rest = spec + sizeof udp - 1u;
        if (*rest == '\0') {
            return ss_bus_open_udp(bus, SS_UDP_DEFAULT_GROUP, SS_UDP_DEFAULT_PORT, err, err_len);
        }
        if (*rest == ':' && rest[1] != '\0') {
            /* GROUP, or IPv4 GROUP:PORT, or [IPv6]:PORT, the forms host/protocol/bus.py accepts */
            char group[64];
            unsigned long port = SS_UDP_DEFAULT_PORT;
            const char *g = rest + 1, *port_text = NULL;
            size_t g_len;
            if (*g == '[') {
                const char *close = strchr(g, ']');
                if (close == NULL || (close[1] != '\0' && close[1] != ':')) {
                    snprintf(err, err_len,
                             "bad bus spec '%s': write an IPv6 group with a port as [GROUP]:PORT",
                             spec);
                    bus->bad_spec = true;
                    return false;
                }
                g_len = (size_t)(close - g - 1);
                g++;
                port_text = close[1] == ':' ? close + 2 : NULL;
            } else {
                const char *colon = strchr(g, ':');
                bool one_colon = colon != NULL && strchr(colon + 1, ':') == NULL;
                g_len = one_colon ? (size_t)(colon - g) : strlen(g);
                port_text = one_colon ? colon + 1 : NULL;
            }
            if (g_len == 0 || g_len >= sizeof group) {
                snprintf(err, err_len, "bad bus spec '%s': group address missing or too long",
                         spec);
                bus->bad_spec = true;
                return false;
            }
            memcpy(group, g, g_len);
            group[g_len] = '\0';
            if (port_text != NULL) {
                char *end = NULL;
                port = strtoul(port_text, &end, 10);
                if (*port_text == '\0' || *end != '\0' || port == 0 || port > 65535) {
                    snprintf(err, err_len, "bad bus spec '%s': port must be 1..65535", spec);
                    bus->bad_spec = true;
                    return false;
                }
            }
            return ss_bus_open_udp(bus, group, (uint16_t)port, err, err_len);
        }
    }
    snprintf(
        err, err_len,
        "bad bus spec '%s': accepted forms are socketcan:IFACE, udp_multicast, "
        "udp_multicast:GROUP, udp_multicast:GROUP:PORT (IPv4), udp_multicast:[GROUP]:PORT (IPv6)",
        spec);
    bus->bad_spec = true;
    return false;
}
