/* The SIL node's CAN transport: one narrow interface, two implementations chosen by a spec string.
 *
 *   socketcan:IFACE          raw SocketCAN socket (vcan0, can0); own frames are not received
 *   udp_multicast[:GROUP]    python-can's udp_multicast wire format (can_msgpack.h) on GROUP
 *                            (default python-can's IPv6 group ff15:7079:7468:6f6e:6465:6d6f:6d63:6173,
 *                            port 43113, hop limit 1); the node's own datagrams are dropped
 */
#ifndef SS_POSIX_BUS_H
#define SS_POSIX_BUS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "ss_can.h"

#define SS_UDP_DEFAULT_GROUP "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"
#define SS_UDP_DEFAULT_PORT  43113u

typedef enum {
    SS_BUS_FRAME = 1,   /* a frame was received */
    SS_BUS_TIMEOUT = 0, /* nothing within the timeout, or a signal interrupted the wait */
    SS_BUS_ERROR = -1,  /* the transport failed (errno set) */
} ss_bus_rx_t;

typedef struct ss_bus ss_bus_t;

typedef struct {
    /* Non-blocking send; false when the transport cannot take the frame now. */
    bool (*send)(ss_bus_t *bus, const ss_can_frame_t *frame);
    /* Wait up to timeout_us for one frame the node may take (classic 11-bit data frames). */
    ss_bus_rx_t (*recv)(ss_bus_t *bus, ss_can_frame_t *frame, uint32_t timeout_us);
    void (*close)(ss_bus_t *bus);
} ss_bus_ops_t;

struct ss_bus {
    const ss_bus_ops_t *ops;
    int rx_fd, tx_fd;
    uint16_t tx_port;      /* udp: own source port, to drop our own datagrams */
    uint32_t rx_ignored;   /* frames not for the node: extended/remote/error/FD, own datagrams */
    uint32_t rx_malformed; /* datagrams that are not a python-can frame map */
    uint32_t tx_frames;    /* frames the transport took (ss_bus_send) */
    char name[96];         /* the resolved spec (groups as inet_ntop writes them), for messages */
    bool bad_spec;         /* after a failed open: the spec itself was wrong (bad input) */
};

/* Open the bus named by spec; on failure returns false with a message in err, and bad_spec
 * tells a spec that names no bus from a bus that could not be opened. */
bool ss_bus_open(ss_bus_t *bus, const char *spec, char *err, size_t err_len);

/* Send one frame (non-blocking) and count it in tx_frames when the transport took it. */
bool ss_bus_send(ss_bus_t *bus, const ss_can_frame_t *frame);

/* Frames the kernel dropped on the receive socket since it opened (its queue was full), read
 * with SO_MEMINFO; false where the kernel does not say (then *dropped is 0). */
bool ss_bus_kernel_drops(const ss_bus_t *bus, uint32_t *dropped);

/* The default spec: socketcan:vcan0 when /sys/class/net/vcan0 exists, else udp_multicast. */
const char *ss_bus_default_spec(void);

bool ss_bus_open_socketcan(ss_bus_t *bus, const char *iface, char *err, size_t err_len);
bool ss_bus_open_udp(ss_bus_t *bus, const char *group, uint16_t port, char *err, size_t err_len);

#endif
