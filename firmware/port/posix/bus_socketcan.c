/* SocketCAN raw transport (vcan0, can0). Kernel loopback stays on so other sockets on this host
 * (the robot, the logger) see the node's frames; the node's own socket does not receive them. */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include "ss_posix_bus.h"

static bool sc_send(ss_bus_t *bus, const ss_can_frame_t *frame)
{
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = frame->id & CAN_SFF_MASK;
    cf.len = frame->len;
    memcpy(cf.data, frame->data, frame->len);
    ssize_t n = send(bus->tx_fd, &cf, sizeof cf, MSG_DONTWAIT);
    return n == (ssize_t)sizeof cf;
}

static ss_bus_rx_t sc_recv(ss_bus_t *bus, ss_can_frame_t *frame, uint32_t timeout_us)
{
    struct pollfd pfd = {.fd = bus->rx_fd, .events = POLLIN, .revents = 0};
    int ready = poll(&pfd, 1, (int)((timeout_us + 999u) / 1000u));
    if (ready <= 0) {
        return (ready == 0 || errno == EINTR) ? SS_BUS_TIMEOUT : SS_BUS_ERROR;
    }
    struct can_frame cf;
    ssize_t n = recv(bus->rx_fd, &cf, sizeof cf, MSG_DONTWAIT);
    if (n < 0) {
        return (errno == EINTR || errno == EAGAIN) ? SS_BUS_TIMEOUT : SS_BUS_ERROR;
    }
    if (n != (ssize_t)sizeof cf || (cf.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) ||
        cf.len > 8u) {
        bus->rx_ignored++;
        return SS_BUS_TIMEOUT;
    }
    frame->id = cf.can_id & CAN_SFF_MASK;
    frame->len = cf.len;
    memset(frame->data, 0, sizeof frame->data);
    memcpy(frame->data, cf.data, cf.len);
    return SS_BUS_FRAME;
}

static void sc_close(ss_bus_t *bus)
{
    if (bus->rx_fd >= 0) {
        close(bus->rx_fd);
    }
    bus->rx_fd = bus->tx_fd = -1;
}

static const ss_bus_ops_t SC_OPS = {sc_send, sc_recv, sc_close};

bool ss_bus_open_socketcan(ss_bus_t *bus, const char *iface, char *err, size_t err_len)
{
    int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) {
        snprintf(err, err_len,
                 "socketcan:%s: cannot open a CAN socket (%s); this kernel may lack CAN "
                 "support, use --bus udp_multicast",
                 iface, strerror(errno));
        return false;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    if (strlen(iface) >= sizeof ifr.ifr_name) {
        snprintf(err, err_len, "socketcan:%s: interface name too long", iface);
        bus->bad_spec = true;
        close(fd);
        return false;
    }
    strcpy(ifr.ifr_name, iface);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
        snprintf(err, err_len, "socketcan:%s: no such interface (%s)", iface, strerror(errno));
        close(fd);
        return false;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        snprintf(err, err_len, "socketcan:%s: bind failed (%s)", iface, strerror(errno));
        close(fd);
        return false;
    }
    bus->ops = &SC_OPS;
    bus->rx_fd = bus->tx_fd = fd;
    snprintf(bus->name, sizeof bus->name, "socketcan:%s", iface);
    return true;
}
