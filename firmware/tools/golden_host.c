/* golden_host.c: the golden-vector runner on the host: `slipsense_golden [IN [OUT]]`, stdin and
 * stdout by default ("-" too). See golden.h for the record format. */
#include <stdio.h>
#include <string.h>

#include "golden.h"

typedef struct {
    FILE *in, *out;
} host_io_t;

static bool host_read_line(void *ctx, char *buf, uint32_t cap, bool *too_long)
{
    host_io_t *h = ctx;
    if (fgets(buf, (int)cap, h->in) == NULL) {
        return false;
    }
    size_t n = strlen(buf);
    if (n > 0u && buf[n - 1u] == '\n') {
        buf[n - 1u] = '\0';
    } else if (!feof(h->in)) {
        *too_long = true;
    }
    return true;
}

static void host_write(void *ctx, const char *s)
{
    host_io_t *h = ctx;
    fputs(s, h->out);
}

int main(int argc, char **argv)
{
    if (argc > 3 || (argc > 1 && (strcmp(argv[1], "-h") == 0 || strcmp(argv[1], "--help") == 0))) {
        fprintf(stderr,
                "usage: slipsense_golden [IN [OUT]]\n"
                "  Runs golden-vector records (M: MLP, C/E/P: contact timing; see\n"
                "  firmware/tools/golden.h) through the firmware core with ss_model_default.\n"
                "  IN   input records (default or '-': stdin)\n"
                "  OUT  results (default or '-': stdout)\n");
        return argc > 3 ? 2 : 0;
    }
    host_io_t h = {stdin, stdout};
    if (argc > 1 && strcmp(argv[1], "-") != 0 && (h.in = fopen(argv[1], "r")) == NULL) {
        fprintf(stderr, "slipsense_golden: error: cannot read %s\n", argv[1]);
        return 2;
    }
    if (argc > 2 && strcmp(argv[2], "-") != 0 && (h.out = fopen(argv[2], "w")) == NULL) {
        fprintf(stderr, "slipsense_golden: error: cannot write %s\n", argv[2]);
        return 2;
    }
    ss_golden_io_t io = {host_read_line, host_write, NULL, &h};
    int rc = ss_golden_run(&io);
    if (fclose(h.out) != 0) {
        rc = 2;
    }
    return rc;
}
