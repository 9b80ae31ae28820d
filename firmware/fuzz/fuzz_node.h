/* A whole node (ss_app on the committed default model) under fuzzing, with a send function that
 * checks every frame the node puts on the bus against the DBC and docs/firmware.md:
 * - only the node's eight frames, 8 bytes, sent from ss_app_poll only, except the TIMING_BIAS
 *   that answers an accepted TIMING_BIAS_COMMAND (one, from ss_app_on_can_rx);
 * - each frame's alive counter steps by exactly 1 modulo 16 per frame attempted;
 * - APEX_* carry a valid check value, Status only from the documented bits (0xFF), the same
 *   Stride and Status in ESTIMATE and PREDICTION, then TIMING_BIAS and PHASE_TIMING of that
 *   stride;
 * - TIMING_BIAS: a valid check value, the filter's state as it is (BiasSum its estimate rounded,
 *   within +-20 ms; Strides min(n, 255) with n <= window; BiasStd unknown exactly when nothing is
 *   averaged, else floor(noise / sqrt(n)); Implausible exactly when something is averaged and
 *   BiasSum lies below the model's floor, SS_MODEL_DEFAULT_BIAS_FLOOR_US); from a poll the stride
 *   just estimated, in an answer the last one;
 * - NODE_STATUS: State 0..3, the model's id, the configured BootId, Uptime never going back,
 *   at most one heartbeat per poll; NODE_COUNTERS right after it, with CmdRejected, RxUnknown
 *   and TxDropped equal to the harness's own tallies modulo 256; NODE_RX right after that with
 *   the receive losses the harness reported; NODE_IDENTITY last, with the model's id, the
 *   configured robot hash and the build's firmware version.
 * The harness may refuse sends (a full mailbox) to exercise TxDropped. */
#ifndef SS_FUZZ_NODE_H
#define SS_FUZZ_NODE_H

#include <stdbool.h>
#include <stdint.h>

#include "slipsense.h"
#include "ss_app.h"

typedef struct ss_fuzz_node ss_fuzz_node_t;

/* Extra per-frame check of a harness, called after the generic ones (may be NULL). */
typedef void (*ss_fuzz_frame_hook)(ss_fuzz_node_t *node, const ss_can_frame_t *frame);

struct ss_fuzz_node {
    ss_app_t app;
    ss_fuzz_frame_hook hook;
    void *hook_ctx;
    uint32_t refuse_mask; /* send k (mod 32) is refused when bit k is set */
    uint32_t n_sent;      /* sends attempted */
    uint32_t n_refused;
    uint32_t cmd_rejected, rx_unknown; /* the harness's tallies from ss_app_on_can_rx results */
    uint32_t rx_lost; /* the receive losses the harness last reported (ss_app_set_rx_lost) */
    bool in_poll;
    bool in_rx;
    unsigned rx_sent; /* frames sent by the current ss_app_on_can_rx */
    unsigned heartbeats_this_poll;
    bool have_counter[SS_APP_N_TX];
    uint8_t last_counter[SS_APP_N_TX];
    bool have_uptime;
    uint32_t last_uptime;
    uint32_t last_id;   /* identifier of the previous frame sent */
    bool have_estimate; /* an APEX_ESTIMATE whose PREDICTION / TIMING is expected next */
    struct slipsense_apex_estimate_t estimate;
    bool expect_bias; /* a TIMING_BIAS of timing_stride is expected next */
    bool expect_timing_stride;
    uint8_t timing_stride;
    bool have_bias_stride;
    uint8_t bias_stride; /* of the last TIMING_BIAS sent from a poll */
};

/* Config from two fuzz bytes (debounce, stuck timeout and heartbeat period scaled small so the
 * fuzzer reaches their edges), then ss_app_init on ss_model_default; checks that it succeeds. */
void ss_fuzz_node_init(ss_fuzz_node_t *node, uint32_t cfg_bits, ss_fuzz_frame_hook hook,
                       void *hook_ctx);

/* ss_app_set_rx_lost + ss_app_poll with the frame checks armed: a port whose receive path lost
 * rx_lost frames since boot (the harness draws it from the time, so it moves and wraps). */
void ss_fuzz_node_poll(ss_fuzz_node_t *node, uint32_t now_us);

/* ss_app_on_can_rx, tallying the result; checks the result's class and that nothing is sent but
 * the answer to an accepted TIMING_BIAS_COMMAND (node->rx_sent says how many were). */
ss_rx_result_t ss_fuzz_node_rx(ss_fuzz_node_t *node, const ss_can_frame_t *frame);

#endif /* SS_FUZZ_NODE_H */
