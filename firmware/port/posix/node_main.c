/* slipsense_node: the firmware's core and application as a host process on a CAN bus (SIL).
 *
 * The port does for the application what the STM32 port's interrupts and main loop do: it feeds
 * received frames to ss_app_on_can_rx(), contact edges to ss_app_on_edge(), and calls
 * ss_app_poll() with the current time. SIL stimulus frames (SIM_CONTACT_EDGE, SIM_CLOCK) stand in
 * for the timer input capture and are handled here, not by the application.
 *
 * Clock modes:
 *   lockstep   the node's clock is the simulated time in SIM_CONTACT_EDGE / SIM_CLOCK frames;
 *              nothing depends on the host's timing, so runs are deterministic
 *   real time  CLOCK_MONOTONIC microseconds (32-bit, wrapping); edges are stamped on arrival, or
 *              with the frame's EdgeTime (--edge-time frame, for a simulator sharing this clock)
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "ss_linked_model.h"
#include "slipsense.h"
#include "ss_app.h"
#include "ss_posix_bus.h"

/* The robot's free leg length L (the exporter writes it into the model header): the longest leg
 * command accepted. */
#define SS_NODE_LEG_LENGTH_M (SS_LINKED_MODEL_LEG_LENGTH_M)

static volatile sig_atomic_t g_stop = 0;

static void on_signal(int sig)
{
    g_stop = sig;
}

typedef struct {
    const char *bus_spec;
    bool lockstep;
    bool edge_time_from_frame;
    long boot_id; /* -1: drawn at start */
    long debounce_us, stuck_timeout_us, heartbeat_us;
    double leg_length_m;
    long timing_bias_us;
    bool timing_bias_frozen;
    bool quiet;
} node_options_t;

static void usage(FILE *out)
{
    fprintf(
        out,
        "usage: slipsense_node [--bus SPEC] [--lockstep] [--edge-time arrival|frame]\n"
        "                      [--boot-id N] [--debounce-us US] [--stuck-timeout-us US]\n"
        "                      [--heartbeat-us US] [--leg-length-m L] [--timing-bias-us US]\n"
        "                      [--timing-bias-frozen] [--quiet] [--help]\n"
        "\n"
        "The slipsense firmware (core, application, the linked network: ss_linked_model.h) as a\n"
        "host process on a CAN bus, for software-in-the-loop runs. Runs until "
        "SIGINT/SIGTERM/SIGHUP.\n"
        "\n"
        "  --bus SPEC            socketcan:IFACE (vcan0, can0), udp_multicast (python-can's\n"
        "                        default group %s, port %u),\n"
        "                        udp_multicast:GROUP, udp_multicast:GROUP:PORT (IPv4) or\n"
        "                        udp_multicast:[GROUP]:PORT (IPv6). Default: socketcan:vcan0\n"
        "                        when that interface exists, else udp_multicast.\n"
        "  --lockstep            the node's clock follows SIM_CONTACT_EDGE/SIM_CLOCK times\n"
        "                        (deterministic); default: real time (CLOCK_MONOTONIC)\n"
        "  --edge-time MODE      real time only: stamp edges on 'arrival' (default) or with\n"
        "                        the frame's EdgeTime ('frame')\n"
        "  --boot-id N           NODE_STATUS.BootId 0..255 (default: drawn at start)\n"
        "  --debounce-us US      minimum phase duration; shorter edge pairs are bounces\n"
        "                        (default: the application's, 5000)\n"
        "  --stuck-timeout-us US no edge for this long is a stuck switch (default: the\n"
        "                        application's, 2000000)\n"
        "  --heartbeat-us US     NODE_STATUS/NODE_COUNTERS period (default 100000)\n"
        "  --leg-length-m L      the robot's free leg length: longest leg command accepted\n"
        "                        (default: the model header's, else the application's 1 m)\n"
        "  --timing-bias-us US   the foot switch's timing bias: touchdown lateness plus\n"
        "                        liftoff earliness, -20000..20000 us (default 0). Where the\n"
        "                        self-calibration starts; with --timing-bias-frozen, or a\n"
        "                        model that cannot self-calibrate, the fixed correction\n"
        "  --timing-bias-frozen  start with the self-calibration frozen at --timing-bias-us;\n"
        "                        TIMING_BIAS_COMMAND learn starts it (default: learning)\n"
        "  --quiet               no start/stop lines on stdout\n"
        "  --help                this text\n",
        SS_UDP_DEFAULT_GROUP, SS_UDP_DEFAULT_PORT);
}

static bool parse_long(const char *text, long lo, long hi, long *out)
{
    char *end = NULL;
    errno = 0;
    long v = strtol(text, &end, 0);
    if (errno != 0 || end == text || *end != '\0' || v < lo || v > hi) {
        return false;
    }
    *out = v;
    return true;
}

static const struct option k_longopts[] = {
    {"bus", required_argument, NULL, 'b'},
    {"lockstep", no_argument, NULL, 'l'},
    {"edge-time", required_argument, NULL, 'e'},
    {"boot-id", required_argument, NULL, 'i'},
    {"debounce-us", required_argument, NULL, 'd'},
    {"stuck-timeout-us", required_argument, NULL, 's'},
    {"heartbeat-us", required_argument, NULL, 'H'},
    {"leg-length-m", required_argument, NULL, 'L'},
    {"timing-bias-us", required_argument, NULL, 't'},
    {"timing-bias-frozen", no_argument, NULL, 'f'},
    {"quiet", no_argument, NULL, 'q'},
    {"help", no_argument, NULL, 'h'},
    {NULL, 0, NULL, 0},
};

/* The option's name and accepted values, for the bad-value message. */
static const char *option_rule(int c)
{
    switch (c) {
    case 'e': return "edge-time (arrival or frame)";
    case 'i': return "boot-id (0..255)";
    case 'd': return "debounce-us (0..10000000)";
    case 's': return "stuck-timeout-us (1..1073741824)";
    case 'L': return "leg-length-m (0 < L <= 6.5535)";
    case 't': return "timing-bias-us (-20000..20000)";
    default: return "heartbeat-us (1000..10000000)";
    }
}

static bool parse_leg_length(const char *text, double *out)
{
    char *end = NULL;
    *out = strtod(text, &end);
    return end != text && *end == '\0' && *out > 0.0 && *out <= 6.5535;
}

/* Stores the value of the option with an argument c (optarg); false when it is out of range. */
static bool set_option_value(int c, node_options_t *o)
{
    switch (c) {
    case 'b': o->bus_spec = optarg; return true;
    case 'e':
        o->edge_time_from_frame = strcmp(optarg, "frame") == 0;
        return strcmp(optarg, "arrival") == 0 || o->edge_time_from_frame;
    case 'i': return parse_long(optarg, 0, 255, &o->boot_id);
    case 'd': return parse_long(optarg, 0, 10000000, &o->debounce_us);
    case 's': return parse_long(optarg, 1, SS_APP_MAX_STUCK_TIMEOUT_US, &o->stuck_timeout_us);
    case 'H': return parse_long(optarg, 1000, 10000000, &o->heartbeat_us);
    case 'L': return parse_leg_length(optarg, &o->leg_length_m);
    default: /* 't' */
        return parse_long(optarg, -SS_SELFCAL_MAX_BIAS_US, SS_SELFCAL_MAX_BIAS_US,
                          &o->timing_bias_us);
    }
}

/* 0, or the exit status: 2 for a bad command line (after its message). --help exits here. */
static int parse_options(int argc, char **argv, node_options_t *o)
{
    int c;
    while ((c = getopt_long(argc, argv, "", k_longopts, NULL)) != -1) {
        switch (c) {
        case 'l': o->lockstep = true; continue;
        case 'f': o->timing_bias_frozen = true; continue;
        case 'q': o->quiet = true; continue;
        case 'h': usage(stdout); exit(0);
        case 'b':
        case 'e':
        case 'i':
        case 'd':
        case 's':
        case 'H':
        case 'L':
        case 't': break;
        default: usage(stderr); return 2;
        }
        if (!set_option_value(c, o)) {
            fprintf(stderr, "slipsense_node: error: bad value '%s' for --%s\n", optarg,
                    option_rule(c));
            return 2;
        }
    }
    if (optind < argc) {
        fprintf(stderr, "slipsense_node: error: unexpected argument '%s'\n", argv[optind]);
        return 2;
    }
    return 0;
}

static uint32_t monotonic_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    uint64_t us = (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
    return (uint32_t)us; /* the target's 32-bit microsecond timer wraps the same way */
}

static uint8_t draw_boot_id(void)
{
    uint8_t b = 0;
    int fd = open("/dev/urandom", O_RDONLY);
    if (fd < 0 || read(fd, &b, 1) != 1) {
        b = (uint8_t)(monotonic_us() ^ (uint32_t)getpid());
    }
    if (fd >= 0) {
        close(fd);
    }
    return b;
}

static bool send_frame(void *ctx, const ss_can_frame_t *frame)
{
    return ss_bus_send(ctx, frame);
}

typedef struct {
    uint32_t edges, clocks, rx_app, stimulus_rejected;
} port_counts_t;

/* A SIL stimulus frame: handled by the port, never passed to the application. */
static void on_stimulus(ss_app_t *app, const ss_can_frame_t *f, const node_options_t *o,
                        uint32_t *clock_us, port_counts_t *pc)
{
    if (f->id == SLIPSENSE_SIM_CONTACT_EDGE_FRAME_ID) {
        struct slipsense_sim_contact_edge_t edge;
        if (slipsense_sim_contact_edge_unpack(&edge, f->data, f->len) != 0) {
            pc->stimulus_rejected++;
            return;
        }
        uint32_t t = (o->lockstep || o->edge_time_from_frame) ? edge.edge_time : monotonic_us();
        if (o->lockstep) {
            *clock_us = t;
        }
        pc->edges++;
        ss_app_on_edge(app, t, edge.contact != 0u);
    } else {
        struct slipsense_sim_clock_t tick;
        if (slipsense_sim_clock_unpack(&tick, f->data, f->len) != 0) {
            pc->stimulus_rejected++;
            return;
        }
        pc->clocks++;
        if (o->lockstep) {
            *clock_us = tick.sim_time;
        }
    }
}

/* SIGINT, SIGTERM and SIGHUP end the main loop; no SA_RESTART, so a signal ends the current
 * wait at once. SIGHUP: its terminal closed, stop the same clean way. */
static void install_stop_signals(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGHUP, &sa, NULL);
}

/* The application's configuration: its defaults, overridden by the options given. */
static void app_config_from_options(const node_options_t *o, ss_bus_t *bus, ss_app_config_t *cfg)
{
    ss_app_config_defaults(cfg);
    cfg->send = send_frame;
    cfg->send_ctx = bus;
    cfg->boot_id = o->boot_id >= 0 ? (uint8_t)o->boot_id : draw_boot_id();
    if (o->heartbeat_us >= 0) {
        cfg->heartbeat_period_us = (uint32_t)o->heartbeat_us;
    }
    if (o->debounce_us >= 0) {
        cfg->debounce_us = (uint32_t)o->debounce_us;
    }
    if (o->stuck_timeout_us >= 0) {
        cfg->stuck_timeout_us = (uint32_t)o->stuck_timeout_us;
    }
    if (o->leg_length_m > 0.0) {
        cfg->leg_length_max_raw = (uint16_t)lround(o->leg_length_m * 1e4);
    }
    if (cfg->default_leg_length_raw > cfg->leg_length_max_raw) {
        cfg->default_leg_length_raw = cfg->leg_length_max_raw;
    }
    cfg->timing_bias_us = (int32_t)o->timing_bias_us;
    cfg->timing_bias_frozen = o->timing_bias_frozen;
    cfg->robot_hash = SS_LINKED_MODEL_ROBOT_HASH;
    cfg->timing_bias_floor_us = SS_LINKED_MODEL_BIAS_FLOOR_US;
}

/* false when the application refuses its configuration. A model failing its check is only a
 * warning: like the target, the node still runs, in FAULT state (heartbeats only). */
static bool start_app(ss_app_t *app, const ss_app_config_t *cfg)
{
    if (ss_app_init(app, &SS_LINKED_MODEL, cfg)) {
        return true;
    }
    if (app->init_status == SS_APP_ERR_CONFIG) {
        fprintf(stderr, "slipsense_node: error: the application refused its configuration\n");
        return false;
    }
    fprintf(stderr, "slipsense_node: warning: the linked model fails ss_model_check: %s\n",
            ss_model_status_str((ss_model_status_t)app->init_status));
    return true;
}

static void print_ready(const ss_bus_t *bus, const node_options_t *o, const ss_app_config_t *cfg)
{
    printf("slipsense_node: ready on %s, %s clock, boot id %u, model id 0x%04x, robot hash "
           "0x%04x, firmware %u.%u.%u\n",
           bus->name, o->lockstep ? "lockstep" : "real-time", (unsigned)cfg->boot_id,
           (unsigned)SS_LINKED_MODEL.model_id, (unsigned)cfg->robot_hash,
           (unsigned)SS_FW_VERSION_MAJOR, (unsigned)SS_FW_VERSION_MINOR,
           (unsigned)SS_FW_VERSION_PATCH);
    fflush(stdout);
}

/* A received frame: stimulus frames to the port, every other one to the application. */
static void on_frame(ss_app_t *app, const ss_can_frame_t *f, const node_options_t *o,
                     uint32_t *clock_us, port_counts_t *pc)
{
    if (f->id == SLIPSENSE_SIM_CONTACT_EDGE_FRAME_ID || f->id == SLIPSENSE_SIM_CLOCK_FRAME_ID) {
        on_stimulus(app, f, o, clock_us, pc);
    } else {
        pc->rx_app++;
        ss_app_on_can_rx(app, f);
    }
}

/* Receives, polls and sends until a stop signal (0) or a receive error (1). In lockstep the
 * clock starts at 0 and only stimulus frames move it. */
static int run_node(ss_app_t *app, ss_bus_t *bus, const node_options_t *o, port_counts_t *pc)
{
    uint32_t clock_us = o->lockstep ? 0u : monotonic_us();
    while (!g_stop) {
        ss_can_frame_t f;
        /* Real time: wake at least every millisecond for the heartbeat and stuck-switch checks. */
        ss_bus_rx_t got = bus->ops->recv(bus, &f, o->lockstep ? 100000u : 1000u);
        if (got == SS_BUS_ERROR) {
            fprintf(stderr, "slipsense_node: error: receive failed on %s: %s\n", bus->name,
                    strerror(errno));
            return 1;
        }
        if (got == SS_BUS_FRAME) {
            on_frame(app, &f, o, &clock_us, pc);
        }
        if (!o->lockstep) {
            clock_us = monotonic_us();
        }
        uint32_t dropped = 0;
        (void)ss_bus_kernel_drops(bus, &dropped);
        ss_app_set_rx_lost(app, dropped);
        ss_app_poll(app, clock_us);
    }
    return 0;
}

static const char *stop_reason(void)
{
    return g_stop == SIGINT    ? "SIGINT"
           : g_stop == SIGTERM ? "SIGTERM"
           : g_stop == SIGHUP  ? "SIGHUP"
                               : "error";
}

/* The SIL reads "N frames sent" and "M dropped by the kernel" from this line. */
static void print_stopped(ss_bus_t *bus, const port_counts_t *pc)
{
    uint32_t dropped = 0;
    char drops[48] = "kernel drops not counted";
    if (ss_bus_kernel_drops(bus, &dropped)) {
        snprintf(drops, sizeof drops, "%u dropped by the kernel", (unsigned)dropped);
    }
    printf("slipsense_node: stopped (%s): %u edges, %u clock ticks, %u frames to the app, "
           "%u bad stimulus frames, %u ignored, %u malformed datagrams, %u frames sent, %s\n",
           stop_reason(), (unsigned)pc->edges, (unsigned)pc->clocks, (unsigned)pc->rx_app,
           (unsigned)pc->stimulus_rejected, (unsigned)bus->rx_ignored, (unsigned)bus->rx_malformed,
           (unsigned)bus->tx_frames, drops);
    fflush(stdout);
}

int main(int argc, char **argv)
{
    node_options_t o = {NULL, false, false, -1, -1, -1, -1, SS_NODE_LEG_LENGTH_M, 0, false, false};
    int rc = parse_options(argc, argv, &o);
    if (rc != 0) {
        return rc;
    }
    const char *spec = o.bus_spec != NULL ? o.bus_spec : ss_bus_default_spec();
    ss_bus_t bus;
    char err[256];
    if (!ss_bus_open(&bus, spec, err, sizeof err)) {
        fprintf(stderr, "slipsense_node: error: %s\n", err);
        return bus.bad_spec ? 2 : 1; /* a spec that names no bus is a bad command line */
    }
    install_stop_signals();
    ss_app_config_t cfg;
    app_config_from_options(&o, &bus, &cfg);
    static ss_app_t app;
    if (!start_app(&app, &cfg)) {
        bus.ops->close(&bus);
        return 1;
    }
    if (!o.quiet) {
        print_ready(&bus, &o, &cfg);
    }
    port_counts_t pc = {0, 0, 0, 0};
    rc = run_node(&app, &bus, &o, &pc);
    if (!o.quiet) {
        print_stopped(&bus, &pc);
    }
    bus.ops->close(&bus);
    return rc;
}
