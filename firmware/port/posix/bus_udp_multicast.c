/* python-can udp_multicast transport: the same sockets python-can opens (SO_REUSEADDR/PORT, bound
 * to the group's port, group joined on any interface, hop limit 1). Sending uses a second socket on
 * an ephemeral port: multicast loopback delivers every datagram to every local member, the sender
 * included, and that source port from one of this host's addresses (udp_echo.h) is how the node
 * recognises and drops its own frames. */
#define _DEFAULT_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "can_msgpack.h"
#include "ss_posix_bus.h"
#include "udp_echo.h"

typedef union {
    struct sockaddr sa;
    struct sockaddr_in v4;
    struct sockaddr_in6 v6;
    struct sockaddr_storage ss;
} any_addr_t;

#define SEND_WAIT_MS 50 /* the longest a frame waits for room in the send buffer */

/* One destination per process: the node opens one bus. */
static any_addr_t g_dest;
static socklen_t g_dest_len;
static ss_udp_locals_t g_locals; /* this host's addresses, read when the bus opens */

static bool udp_send(ss_bus_t *bus, const ss_can_frame_t *frame)
{
    uint8_t buf[SS_MP_MAX_PACKED];
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    size_t n =
        ss_mp_pack_frame(frame, (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9, buf, sizeof buf);
    if (n == 0) {
        return false;
    }
    /* On a loaded host the loopback delivery of earlier datagrams can run late and leave the
     * send buffer full for a moment (EAGAIN, ENOBUFS): wait for room, up to SEND_WAIT_MS, rather
     * than drop a frame of a stride. */
    for (int waited_ms = 0;; waited_ms++) {
        ssize_t sent = sendto(bus->tx_fd, buf, n, MSG_DONTWAIT, &g_dest.sa, g_dest_len);
        if (sent == (ssize_t)n) {
            return true;
        }
        const bool full = sent < 0 && (errno == EAGAIN || errno == EWOULDBLOCK ||
                                       errno == ENOBUFS || errno == EINTR);
        if (!full || waited_ms >= SEND_WAIT_MS) {
            return false;
        }
        struct pollfd pfd = {.fd = bus->tx_fd, .events = POLLOUT, .revents = 0};
        (void)poll(&pfd, 1, 1); /* 1 ms, or sooner when there is room */
    }
}

static uint16_t source_port(const any_addr_t *from)
{
    return ntohs(from->sa.sa_family == AF_INET6 ? from->v6.sin6_port : from->v4.sin_port);
}

static ss_bus_rx_t udp_recv(ss_bus_t *bus, ss_can_frame_t *frame, uint32_t timeout_us)
{
    struct pollfd pfd = {.fd = bus->rx_fd, .events = POLLIN, .revents = 0};
    int ready = poll(&pfd, 1, (int)((timeout_us + 999u) / 1000u));
    if (ready <= 0) {
        return (ready == 0 || errno == EINTR) ? SS_BUS_TIMEOUT : SS_BUS_ERROR;
    }
    uint8_t buf[4096]; /* python-can's receive buffer size */
    any_addr_t from;
    socklen_t from_len = sizeof from;
    ssize_t n = recvfrom(bus->rx_fd, buf, sizeof buf, MSG_DONTWAIT, &from.sa, &from_len);
    if (n < 0) {
        return (errno == EINTR || errno == EAGAIN) ? SS_BUS_TIMEOUT : SS_BUS_ERROR;
    }
    if (ss_udp_is_own_echo(&from.sa, bus->tx_port, &g_locals)) {
        bus->rx_ignored++; /* our own datagram, looped back */
        return SS_BUS_TIMEOUT;
    }
    switch (ss_mp_unpack_frame(buf, (size_t)n, frame)) {
    case SS_MP_OK: return SS_BUS_FRAME;
    case SS_MP_NOT_CLASSIC: bus->rx_ignored++; return SS_BUS_TIMEOUT;
    default: bus->rx_malformed++; return SS_BUS_TIMEOUT;
    }
}

static void udp_close(ss_bus_t *bus)
{
    if (bus->rx_fd >= 0) {
        close(bus->rx_fd);
    }
    if (bus->tx_fd >= 0) {
        close(bus->tx_fd);
    }
    bus->rx_fd = bus->tx_fd = -1;
}

static const ss_bus_ops_t UDP_OPS = {udp_send, udp_recv, udp_close};

static bool fail(ss_bus_t *bus, char *err, size_t err_len, const char *group, const char *what)
{
    snprintf(err, err_len, "udp_multicast:%s: %s (%s)", group, what, strerror(errno));
    udp_close(bus);
    return false;
}

bool ss_bus_open_udp(ss_bus_t *bus, const char *group, uint16_t port, char *err, size_t err_len)
{
    bool v6 = strchr(group, ':') != NULL;
    int family = v6 ? AF_INET6 : AF_INET;
    memset(&g_dest, 0, sizeof g_dest);
    if (v6) {
        g_dest.v6.sin6_family = AF_INET6;
        g_dest.v6.sin6_port = htons(port);
        if (inet_pton(AF_INET6, group, &g_dest.v6.sin6_addr) != 1 ||
            g_dest.v6.sin6_addr.s6_addr[0] != 0xFFu) {
            snprintf(err, err_len, "udp_multicast:%s: not an IPv6 multicast group (ff00::/8)",
                     group);
            bus->bad_spec = true;
            return false;
        }
        g_dest_len = sizeof g_dest.v6;
    } else {
        g_dest.v4.sin_family = AF_INET;
        g_dest.v4.sin_port = htons(port);
        if (inet_pton(AF_INET, group, &g_dest.v4.sin_addr) != 1 ||
            (ntohl(g_dest.v4.sin_addr.s_addr) >> 28) != 0xEu) {
            snprintf(err, err_len, "udp_multicast:%s: not an IPv4 multicast group (224.0.0.0/4)",
                     group);
            bus->bad_spec = true;
            return false;
        }
        g_dest_len = sizeof g_dest.v4;
    }
    bus->rx_fd = socket(family, SOCK_DGRAM, 0);
    bus->tx_fd = socket(family, SOCK_DGRAM, 0);
    if (bus->rx_fd < 0 || bus->tx_fd < 0) {
        return fail(bus, err, err_len, group, "cannot open a UDP socket");
    }
    int one = 1, hops = 1;
    if (setsockopt(bus->rx_fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) < 0 ||
        setsockopt(bus->rx_fd, SOL_SOCKET, SO_REUSEPORT, &one, sizeof one) < 0) {
        return fail(bus, err, err_len, group, "cannot share the port");
    }
    any_addr_t local;
    memset(&local, 0, sizeof local);
    local.ss.ss_family = (sa_family_t)family;
    if (v6) {
        local.v6.sin6_port = htons(port);
        local.v6.sin6_addr = in6addr_any;
    } else {
        local.v4.sin_port = htons(port);
        local.v4.sin_addr.s_addr = htonl(INADDR_ANY);
    }
    if (bind(bus->rx_fd, &local.sa, v6 ? sizeof local.v6 : sizeof local.v4) < 0) {
        return fail(bus, err, err_len, group, "cannot bind the group's port");
    }
    int joined;
    if (v6) {
        struct ipv6_mreq req = {.ipv6mr_multiaddr = g_dest.v6.sin6_addr, .ipv6mr_interface = 0};
        joined = setsockopt(bus->rx_fd, IPPROTO_IPV6, IPV6_JOIN_GROUP, &req, sizeof req);
        if (joined == 0) {
            joined = setsockopt(bus->tx_fd, IPPROTO_IPV6, IPV6_MULTICAST_HOPS, &hops, sizeof hops);
        }
    } else {
        struct ip_mreq req = {.imr_multiaddr = g_dest.v4.sin_addr,
                              .imr_interface = {htonl(INADDR_ANY)}};
        joined = setsockopt(bus->rx_fd, IPPROTO_IP, IP_ADD_MEMBERSHIP, &req, sizeof req);
        if (joined == 0) {
            joined = setsockopt(bus->tx_fd, IPPROTO_IP, IP_MULTICAST_TTL, &hops, sizeof hops);
        }
    }
    if (joined < 0) {
        return fail(bus, err, err_len, group,
                    "cannot join the multicast group (no multicast route?)");
    }
    /* Bind the sender to an ephemeral port now so its number is known before the first send. */
    any_addr_t tx_local;
    memset(&tx_local, 0, sizeof tx_local);
    tx_local.ss.ss_family = (sa_family_t)family;
    socklen_t tx_len = v6 ? sizeof tx_local.v6 : sizeof tx_local.v4;
    if (bind(bus->tx_fd, &tx_local.sa, tx_len) < 0 ||
        getsockname(bus->tx_fd, &tx_local.sa, &tx_len) < 0) {
        return fail(bus, err, err_len, group, "cannot bind the sending socket");
    }
    bus->tx_port = source_port(&tx_local);
    if (!ss_udp_locals_read(&g_locals)) {
        return fail(bus, err, err_len, group, "cannot list this host's addresses");
    }
    bus->ops = &UDP_OPS;
    /* the group as inet_ntop writes it (lower case, zeros compressed), as the Python tools do */
    char canonical[INET6_ADDRSTRLEN];
    const void *addr = v6 ? (const void *)&g_dest.v6.sin6_addr : (const void *)&g_dest.v4.sin_addr;
    if (inet_ntop(family, addr, canonical, sizeof canonical) == NULL) {
        return fail(bus, err, err_len, group, "cannot format the group address");
    }
    snprintf(bus->name, sizeof bus->name, "udp_multicast:%s%s%s:%u", v6 ? "[" : "", canonical,
             v6 ? "]" : "", (unsigned)port);
    return true;
}
