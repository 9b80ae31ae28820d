/* ss_infer: run the firmware's fixed-point inference (ss_mlp_infer with the linked model,
 * ss_linked_model.h) on raw input vectors, or with --self-calibrate the node's whole stride path
 * (ss_selfcal_estimate, then ss_selfcal_observe) on runs of strides. The firmware backend of `slipsense estimate` and the
 * reference side of the bit-exact tests. */
#include <errno.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ss_linked_model.h"
#include "ss_mlp.h"
#include "ss_selfcal.h"

#define LINE_MAX_CHARS 512
#define MAX_FIELDS     (SS_MLP_MAX_INPUTS + 1u)

/* A line's fields: the run id (--self-calibrate only), then the raw inputs. */
static const char *const k_field_names[MAX_FIELDS] = {
    "run",           "t_flight",      "t_stance",    "phi_td",
    "leg_length_td", "t_stance_prev", "phi_td_prev", "leg_length_td_prev",
};

static void usage(FILE *f)
{
    fputs("usage: ss_infer [--help] [--info] [--self-calibrate]\n"
          "\n"
          "Reads raw input vectors from stdin, one per line: 7 comma-separated int32 values\n"
          "t_flight,t_stance [us], phi_td [1e-4 rad], leg_length_td [1e-4 m], t_stance_prev [us],\n"
          "phi_td_prev [1e-4 rad], leg_length_td_prev [1e-4 m] (docs/fixedpoint.md). A four-input\n"
          "model uses the first four. Empty lines and lines starting with '#' are skipped.\n"
          "Writes one line per vector: out0,out1,out2,out3,status (xdot_i [0.001 m/s], y_i\n"
          "[0.0001 m], xdot_next, y_next, APEX_ESTIMATE.Status bits 1, 32 and 128).\n"
          "Stops at the first malformed line with a message naming the line and field (exit 2).\n"
          "\n"
          "  --help            this text\n"
          "  --info            print the linked model's id, inputs, layer sizes and MACs,\n"
          "                    then exit\n"
          "  --self-calibrate  each line is run,t_flight,...,leg_length_td_prev: a run id (any\n"
          "                    integer) and the 7 raw inputs as measured. Consecutive lines of\n"
          "                    one run are its strides in order; a new run id starts the\n"
          "                    timing-bias filter again (0 us, learning). Each line goes\n"
          "                    through the node's path (correction, check and estimate,\n"
          "                    then the bias network and the filter update; every stride\n"
          "                    usable) and gives out0,out1,out2,out3,status,bias_us, bias_us\n"
          "                    the estimate after this stride's update.\n",
          f);
}

static int print_info(const ss_model_t *m)
{
    printf("model_id=0x%04x n_inputs=%u layers=", (unsigned)m->model_id, (unsigned)m->n_inputs);
    for (uint8_t l = 0; l < m->n_layers; l++) {
        printf("%s%ux%u", l ? "," : "", (unsigned)m->layers[l].n_in, (unsigned)m->layers[l].n_out);
    }
    printf(" macs=%lu\n", (unsigned long)ss_mlp_macs(m));
    return 0;
}

/* Parse one CSV line: with a run id (--self-calibrate, 8 fields: the id, any long long, then 7
 * int32) or without (7 int32). Returns 0, or 1 with a message on stderr. */
static int parse_line(char *line, unsigned long lineno, bool with_run, long long *run,
                      int32_t raw[SS_MLP_MAX_INPUTS])
{
    const unsigned first = with_run ? 0u : 1u; /* index into k_field_names */
    const unsigned n_fields = MAX_FIELDS - first;
    char *p = line;
    for (unsigned k = 0; k < n_fields; k++) {
        const char *name = k_field_names[first + k];
        char *end = NULL;
        errno = 0;
        const long long v = strtoll(p, &end, 10);
        if (end == p) {
            fprintf(stderr, "ss_infer: line %lu: field %u (%s): expected an integer\n", lineno,
                    k + 1u, name);
            return 1;
        }
        const bool is_run = with_run && k == 0u;
        if (errno == ERANGE || (!is_run && (v < INT32_MIN || v > INT32_MAX))) {
            fprintf(stderr, "ss_infer: line %lu: field %u (%s): %.*s is outside %s\n", lineno,
                    k + 1u, name, (int)(end - p), p, is_run ? "int64" : "int32");
            return 1;
        }
        if (is_run) {
            *run = v;
        } else {
            raw[k - (with_run ? 1u : 0u)] = (int32_t)v;
        }
        while (*end == ' ' || *end == '\t') {
            end++;
        }
        const char want = (k + 1u < n_fields) ? ',' : '\0';
        if (*end != want) {
            fprintf(stderr, "ss_infer: line %lu: field %u (%s): ", lineno, k + 1u, name);
            if (want == ',') {
                fprintf(stderr, "expected %u comma-separated fields\n", n_fields);
            } else {
                fprintf(stderr, "trailing characters\n");
            }
            return 1;
        }
        p = end + 1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    const ss_model_t *model = &SS_LINKED_MODEL;
    bool self_calibrate = false;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
            usage(stdout);
            return 0;
        }
        if (strcmp(argv[i], "--info") == 0) {
            return print_info(model);
        }
        if (strcmp(argv[i], "--self-calibrate") == 0) {
            self_calibrate = true;
            continue;
        }
        fprintf(stderr, "ss_infer: unknown option %s\n", argv[i]);
        usage(stderr);
        return 2;
    }
    const ss_model_status_t st = ss_model_check(model);
    if (st != SS_MODEL_OK) {
        fprintf(stderr, "ss_infer: the linked model fails ss_model_check: %s\n",
                ss_model_status_str(st));
        return 3;
    }

    char line[LINE_MAX_CHARS];
    unsigned long lineno = 0;
    ss_selfcal_t selfcal;
    bool have_run = false;
    long long last_run = 0;
    while (fgets(line, sizeof line, stdin) != NULL) {
        lineno++;
        size_t len = strlen(line);
        if (len == sizeof line - 1u && line[len - 1u] != '\n') {
            fprintf(stderr, "ss_infer: line %lu: longer than %d characters\n", lineno,
                    LINE_MAX_CHARS - 2);
            return 2;
        }
        while (len > 0u && (line[len - 1u] == '\n' || line[len - 1u] == '\r')) {
            line[--len] = '\0';
        }
        if (len == 0u || line[0] == '#') {
            continue;
        }
        int32_t raw[SS_MLP_MAX_INPUTS];
        long long run = 0;
        if (parse_line(line, lineno, self_calibrate, &run, raw) != 0) {
            return 2;
        }
        int32_t out[SS_MLP_N_OUTPUTS];
        uint8_t status = 0;
        if (!self_calibrate) {
            (void)ss_mlp_infer(model, raw, out, &status);
            printf("%ld,%ld,%ld,%ld,%u\n", (long)out[0], (long)out[1], (long)out[2], (long)out[3],
                   (unsigned)status);
            continue;
        }
        if (!have_run || run != last_run) {
            ss_selfcal_init(&selfcal, model, 0, false);
            have_run = true;
            last_run = run;
        }
        (void)ss_selfcal_estimate(&selfcal, model, raw, out, &status);
        (void)ss_selfcal_observe(&selfcal, model, raw, out, true);
        printf("%ld,%ld,%ld,%ld,%u,%ld\n", (long)out[0], (long)out[1], (long)out[2], (long)out[3],
               (unsigned)status, (long)ss_selfcal_bias_us(&selfcal));
    }
    if (ferror(stdin)) {
        fprintf(stderr, "ss_infer: read error on stdin\n");
        return 2;
    }
    return 0;
}
