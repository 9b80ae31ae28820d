/* golden.h: the golden-vector runner, one source for the host build and the ARM image under QEMU.
 *
 * Input, one record per line (fields separated by spaces; '#' starts a comment line):
 *   M r0 r1 r2 r3 r4 r5 r6     run ss_mlp_infer(ss_model_default) on 7 int32 raw inputs
 *   B run r0 r1 .. r6          one stride of run `run` through the self-calibration
 *                              (ss_selfcal_estimate, then ss_selfcal_observe; a new run id
 *                              starts the filter again)
 *   N r0 r1 .. r10             run the linked model's switch-noise network (ss_innovation.h)
 *                              on 11 int32 raw inputs
 *   C debounce_us stuck_us     (re)initialise the contact-timing state machine
 *   E t_us closed              feed one edge (closed 0/1) to ss_contact_on_edge
 *   P now_us                   ss_contact_poll
 *   I                          describe the linked model
 *   S boot_id                  (re)start the whole application (ss_app_init, core defaults
 *                              and the model's timing-bias floor)
 *   X t_us closed              ss_app_on_edge
 *   T now_us                   ss_app_poll
 *   R id len b0 .. b7          ss_app_on_can_rx (len data bytes given, 0..8, decimal)
 *   K kind                     target only: crash on purpose (1 undefined instruction, 2 read
 *                              of an unmapped address); the fault handler records it and resets,
 *                              and the restarted image appends the "fault: ..." line and exits
 * Output, one line per input record:
 *   M o0 o1 o2 o3 status       (rc -1 from ss_mlp_infer prints "M error")
 *   B o0 o1 o2 o3 status bias_us  (the bias estimate after the stride's update)
 *   N residual_us status       (the residual in microseconds, its OUT_OF_REGION and
 *                              SATURATED bits; a model without the network: an ERROR line)
 *   C debounce_us stuck_us
 *   E event [t_flight t_stance t_td t_lo index flags]   (stride fields only for event 3)
 *   P stuck stuck_events debounce_rejects missing_edges
 *   I model_id n_inputs n_layers macs check_layers  (macs: multiply-accumulates per inference,
 *                                                   the check's included; check_layers 0: none)
 *   S ok                       (ok: 1 when ss_app_init accepted config and model)
 *   X pushed
 *   F id len b0 .. b(len-1)    one per frame the application sent during the record, then
 *   T frames                   (for T) or R result frames (for R: ss_rx_result_t)
 * and a last line "END records N". A bad line stops the run with
 * "ERROR line L: <field>: <reason>" and a failing exit status.
 */
#ifndef SS_GOLDEN_H
#define SS_GOLDEN_H

#include <stdbool.h>
#include <stdint.h>

typedef struct {
    /* Next input line without its newline into buf (NUL-terminated); false at end of input. A
     * line longer than cap - 1 sets *too_long. */
    bool (*read_line)(void *ctx, char *buf, uint32_t cap, bool *too_long);
    /* Write a NUL-terminated string. */
    void (*write)(void *ctx, const char *s);
    /* Crash on purpose (K records); NULL where that is not supported (the host). */
    void (*crash)(void *ctx, int kind);
    void *ctx;
} ss_golden_io_t;

/* Runs every record; returns 0 when all lines were valid, 1 otherwise. */
int ss_golden_run(const ss_golden_io_t *io);

#endif /* SS_GOLDEN_H */
